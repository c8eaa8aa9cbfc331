import sys, polars as pl
from ecorust.sumo import dataset_scenario, run
inter = sys.argv[1]; hour = sys.argv[2]; steps = int(sys.argv[3])
for spec in sys.argv[4:]:
    sc = dataset_scenario("salt-lake-city", inter, hour=hour, penetration=1.0, horizon_steps=steps)
    r = run(sc, spec, 0, safety=False, score_emissions=False)
    t = r.trajectories.filter(pl.col("segment") == "approach")
    occ = t.group_by("leg", "t").len().group_by("leg").agg(pl.col("len").mean().alias("on_approach"), pl.col("len").max().alias("max"))
    stand = t.filter(pl.col("speed") < 0.5).group_by("leg", "t").len().group_by("leg").agg(pl.col("len").sum().alias("standing_veh_steps"))
    slow = t.filter((pl.col("speed") >= 0.5) & (pl.col("speed") < 5)).group_by("leg").len().rename({"len": "slow_veh_steps"})
    print(spec, r.metrics["upstream_wait_s"], r.metrics["throughput_veh"])
    print(occ.join(stand, on="leg").join(slow, on="leg").sort("leg"))
