import sys, polars as pl
from ecorust.sumo import dataset_scenario, run
inter = sys.argv[1]; hour = sys.argv[2]; steps = int(sys.argv[3])
for spec in sys.argv[4:]:
    sc = dataset_scenario("salt-lake-city", inter, hour=hour, penetration=1.0, horizon_steps=steps)
    r = run(sc, spec, 0, safety=False, score_emissions=True)
    v = r.vehicles
    warm = sc.warmup_steps * sc.step_s; end = steps * sc.step_s
    w = v.filter((pl.col("depart_s") >= warm) & (pl.col("depart_s") < end)).with_columns(ins=(pl.col("actual_depart_s").fill_null(end).clip(upper_bound=end) - pl.col("depart_s")).clip(lower_bound=0))
    ins = w.group_by("origin").agg(pl.col("ins").mean(), pl.len()).sort("origin")
    a = r.approaches.select("leg", "upstream_wait_s", "inflow_vph").join(ins, left_on="leg", right_on="origin")
    print(spec, "E g/veh", r.emissions["co2_g_per_vehicle"][0], "wait", r.metrics["upstream_wait_s"], "thr", r.metrics["throughput_veh"])
    print(a.with_columns(feeder=pl.col("upstream_wait_s") - pl.col("ins")))
