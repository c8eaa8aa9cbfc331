"""Is `plan`'s shorter mean minimum TTC a new hazard or a composition effect? (issue 13, session 22)

Session 21's SSM run (`../issue-13-session18/peak_safety/`) found every conflict count a third lower under `plan`
and `brisk` than under human driving, yet the mean over conflicts of their minimum TTC 0.08 s shorter. A mean over
a set that shrinks by a third can fall without any conflict getting closer. This script keeps the conflicts
themselves (SUMO's SSM device, `ecorust.sumo.run(..., safety=True)`: one row per conflict with its minimum TTC,
maximum DRAC and the two vehicles) and writes them to `conflicts.parquet` with, per conflict, where the ego vehicle
was at its minimum-TTC time (segment, speed, whether it was controlled). `ssm_compare.py` then forms:

- the number of conflicts per run with minimum TTC below t, for t = 0.5, 1, 1.5, 2, 2.5, 3 s (the counting
  distribution; a controller whose counts are lower at every t has fewer conflicts at every severity);
- matched conflicts: the same (ego, foe) pair in the same intersection and seed under both controllers (the demand
  and the vehicle ids depend on the seed only), their minimum TTC paired.

Run from the repository root (about 30 min on 2 cores for 40 intersections × 2 seeds × 3 controllers):

    .venv/bin/python docs/notes/issue-13-session22/ssm_conflicts.py --seeds 2 --workers 2

`--adoption A` (session 24) runs the controllers at that share of controlled vehicles (default 1); `--first-seed S`
(session 26) starts the seeds at S (default 0).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import polars as pl

from ecorust.sumo import dataset_scenario
from ecorust.sumo.runner import run_many

HERE = Path(__file__).resolve().parent


def where(result) -> pl.DataFrame:
    """The conflicts of one run with the ego's segment, speed and control state at its minimum-TTC time."""
    conflicts = result.conflicts
    if conflicts is None or not conflicts.height:
        return pl.DataFrame()
    at = conflicts.with_columns(pl.col("ttc_time").fill_nan(pl.col("begin")).alias("at"))
    state = result.trajectories.select(
        pl.col("vehicle_id").alias("ego"), pl.col("t").alias("at"), pl.col("segment").alias("ego_segment"),
        pl.col("speed").alias("ego_speed_mps"), pl.col("controlled").alias("ego_controlled"))
    return at.join(state, on=["ego", "at"], how="left").drop("at")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--intersections", default=",".join(str(i) for i in range(40)))
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--first-seed", type=int, default=0,
                        help="seeds --first-seed … --first-seed + --seeds − 1 (session 26: held-out SSM seeds)")
    parser.add_argument("--controllers", default="human;plan;brisk")
    parser.add_argument("--hour", default="peak")
    parser.add_argument("--horizon", type=int, default=1500)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=HERE / "ssm")
    parser.add_argument("--adoption", type=float, default=1.0,
                        help="share of controlled vehicles (session 24; the human runs do not depend on it)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    controllers = args.controllers.split(";")
    start = time.time()
    for intersection in args.intersections.split(","):
        path = args.out / f"conflicts_{intersection}.parquet"
        if path.exists():  # resumable: one file per intersection
            continue
        scenario = dataset_scenario("salt-lake-city", intersection, hour=args.hour, penetration=args.adoption,
                                    horizon_steps=args.horizon)
        tasks = [(scenario, controller, seed) for controller in controllers for seed in range(args.first_seed, args.first_seed + args.seeds)]
        results = run_many(tasks, workers=args.workers, safety=True, score_emissions=False)
        frames, runs = [], []
        for result in results:
            if result.failed:
                raise SystemExit(f"intersection {intersection} {result.controller} seed {result.seed}: {result.error}")
            runs.append({"intersection": intersection, "controller": result.controller, "seed": int(result.seed),
                         "conflicts": result.metrics["conflicts"], "ttc_min_s": result.metrics["ttc_min_s"],
                         "vehicles_through": result.metrics.get("throughput_veh")})
            frame = where(result)
            if frame.height:
                frames.append(frame.with_columns(intersection=pl.lit(intersection), controller=pl.lit(result.controller),
                                                 seed=pl.lit(int(result.seed))))
        table = pl.concat(frames, how="diagonal_relaxed") if frames else pl.DataFrame()
        table.write_parquet(path)
        pl.DataFrame(runs).write_parquet(args.out / f"runs_{intersection}.parquet")
        print(f"intersection {intersection}: {table.height} conflicts ({time.time() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
