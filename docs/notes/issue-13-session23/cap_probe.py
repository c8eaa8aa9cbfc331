"""Probe of car-following caps on single real approaches (issue 13, session 23): SSM conflicts and CO2.

For each intersection and controller spec, one run of 1,500 steps at peak, 100 % adoption, seed 0, with SUMO's SSM
device; printed: conflicts with minimum TTC < 0.5 s and < 1 s, the largest DRAC, the conflicts with TTC < 0.5 s
whose ego is controlled, CO2 per vehicle (neuralmoves) and throughput.

    .venv/bin/python docs/notes/issue-13-session23/cap_probe.py --intersections 0,9 --controllers "human;plan"
"""
from __future__ import annotations

import argparse
import multiprocessing as mp

import polars as pl

from ecorust.sumo import dataset_scenario, run
from ecorust.sumo.metrics import run_co2_per_vehicle, severe_conflicts


def one(arguments: tuple[str, str, int]) -> dict:
    intersection, spec, seed = arguments
    scenario = dataset_scenario("salt-lake-city", intersection, hour="peak", penetration=1.0, horizon_steps=1500)
    result = run(scenario, spec, seed, safety=True)
    conflicts = result.conflicts
    controlled = set(result.trajectories.filter(pl.col("controlled"))["vehicle_id"].cast(pl.String).unique())
    close = conflicts.filter(pl.col("ttc_s") < 0.5) if conflicts.height else conflicts
    return {"intersection": intersection, "controller": spec, "seed": seed,
            "ttc<0.5": severe_conflicts(conflicts, 0.5), "ttc<1": severe_conflicts(conflicts, 1.0),
            "ttc<0.5 controlled ego": int(close["ego"].cast(pl.String).is_in(list(controlled)).sum()) if close.height else 0,
            "max_drac": float(conflicts["drac_mps2"].max()) if conflicts.height else 0.0,
            "co2_g_per_veh": run_co2_per_vehicle(result), "throughput_vph": result.metrics.get("throughput_vph")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--intersections", default="0,9")
    parser.add_argument("--controllers", default="human;plan")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    tasks = [(i, c, s) for i in args.intersections.split(",") for c in args.controllers.split(";")
             for s in range(args.seeds)]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = pool.map(one, tasks, chunksize=1)
    with pl.Config(tbl_width_chars=220, tbl_cols=-1, tbl_rows=-1, fmt_str_lengths=60):
        print(pl.DataFrame(rows))


if __name__ == "__main__":
    main()
