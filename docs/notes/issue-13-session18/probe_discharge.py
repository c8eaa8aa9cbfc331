"""Where `plan` loses capacity against `brisk` at 100 % (issue 13, session 21): on the intersections of the largest
gap (SLC 20 and 36, peak, seed 0, 1,500 steps), per controller: vehicles through the stop lines, the share of
vehicles that stood (< 0.5 m/s) on the approach, the mean time per vehicle standing and crawling (0.5–3 m/s) on the
approach, the mean speed at the stop line (a vehicle's first step past the `approach` segment; the trajectories carry
no lane, so per-lane headways cannot be formed), and the mean positive acceleration in the junction and on the exit
leg. Run from the repository root:

    .venv/bin/python docs/notes/issue-13-session18/probe_discharge.py
"""
import numpy as np
import polars as pl

from ecorust.sumo import dataset_scenario, run

DT = 0.5
for intersection in ("20", "36"):
    scenario = dataset_scenario("salt-lake-city", intersection, hour="peak", penetration=1.0, horizon_steps=1500)
    for spec in ("human", "brisk", "plan"):
        result = run(scenario, spec, seed=0)
        t = result.trajectories.sort("vehicle_id", "t")
        on = t.filter(pl.col("segment") == "approach")
        per = on.group_by("vehicle_id").agg(
            leg=pl.col("leg").first(), stood=(pl.col("speed") < 0.5).any(),
            standing_s=(pl.col("speed") < 0.5).sum() * DT,
            crawling_s=((pl.col("speed") >= 0.5) & (pl.col("speed") < 3.0)).sum() * DT)
        cross = per
        at_line = (t.filter(pl.col("segment") != "approach").group_by("vehicle_id")
                   .agg(pl.col("speed").sort_by("t").first().alias("v_line")))
        beyond = t.filter((pl.col("segment") != "approach") & (pl.col("accel") > 0.05))["accel"].to_numpy()
        print(f"SLC {intersection:>2s} {spec:6s} through {result.metrics['throughput_veh']:5.0f}  "
              f"speed at the line {at_line['v_line'].mean():4.1f} m/s  stood {cross['stood'].mean():.2f}  standing {per['standing_s'].mean():5.1f} s  "
              f"crawling {per['crawling_s'].mean():5.1f} s  accel past the line {beyond.mean():.2f} m/s²", flush=True)
