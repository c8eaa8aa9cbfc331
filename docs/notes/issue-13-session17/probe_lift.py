import numpy as np, polars as pl
from ecorust.sumo import dataset_scenario, run
from ecorust.emissions import load_suite
for lift in (False, True):
    sc = dataset_scenario("salt-lake-city", "3", hour="peak", penetration=1.0, horizon_steps=600, lift_accel_limit=lift)
    for spec in (["human"] if not lift else []) + ["plan"]:
        r = run(sc, spec, seed=0, safety=True)
        t = r.trajectories
        pos = t.filter(pl.col("accel") > 0.05)
        print(lift, spec, "accel>0 quantiles", np.quantile(pos["accel"].to_numpy(), [0.5, 0.9, 0.99]).round(2),
              {k: round(r.metrics[k], 3) for k in ("throughput_veh", "upstream_wait_s", "delay_s") if k in r.metrics},
              {k: v for k, v in r.metrics.items() if "co2" in k.lower()} , r.metrics.get("collisions"))
