import sys, polars as pl
from ecorust.sumo import dataset_scenario, run
pl.Config.set_tbl_rows(80); pl.Config.set_tbl_cols(20); pl.Config.set_tbl_width_chars(250)
inter = sys.argv[1]; steps = int(sys.argv[2]); ctrls = sys.argv[3].split(";"); seed = int(sys.argv[4]) if len(sys.argv) > 4 else 0
for c in ctrls:
    sc = dataset_scenario("salt-lake-city", inter, hour="peak", penetration=1.0, horizon_steps=steps)
    r = run(sc, c, seed, safety=False)
    t = r.trajectories
    v = r.vehicles
    print("==", c, r.metrics["throughput_vph"], "stops", round(r.metrics["stops"], 2), "delay", round(r.metrics["delay_s"], 1))
    if c == ctrls[0]:
        print(v.columns)
    # per leg: vehicles reaching exit segment
    ex = t.group_by("vehicle_id").agg(leg=pl.col("leg").first(), exited=(pl.col("segment") == "exit").any(), stand=(pl.col("speed") < 0.5).sum() * 0.5)
    print(ex.group_by("leg").agg(n=pl.len(), exited=pl.col("exited").sum(), stand=pl.col("stand").mean()).sort("leg"))
    j = ex.join(v.select("vehicle_id", "turn"), on="vehicle_id", how="left")
    print(j.filter(pl.col("leg") == "A").group_by("turn").agg(n=pl.len(), exited=pl.col("exited").sum(), stand=pl.col("stand").mean()).sort("turn"))
