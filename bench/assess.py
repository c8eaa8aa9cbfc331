"""Benchmark of the main job: wall time against the printed estimate, per-run costs, stage shares.

Runs ``ecorust assess`` (library call) on a dataset and profile into a temporary folder,
``--repeat`` times, and prints for each run:

- the workload: intersections, simulations (nominal and stress), scenarios, the load average
  before and after (a benchmark on a busy machine measures the other jobs too);
- wall time per stage and its share; the printed estimate and the ratio actual / estimate
  (the target is 0.7–1.3 on an idle machine);
- the measured mean CPU seconds per run kind (model-based controller, learned policy, with the
  SSM safety device, stress run) next to the cost model of :mod:`ecorust.assess.profiles`;
- scenarios per second end to end, and the baseline: the naive approach that re-simulates every
  scenario (one SUMO run per scenario, controller and seed instead of one per simulation key),
  estimated from the measured mean SUMO time per run, and the ratio.

Usage::

    .venv/bin/python bench/assess.py [--profile quick] [--dataset sample-city] [--workers 2] [--repeat 3]

The issue-14 acceptance run (quick profile, sample city, 2 idle cores, 3 times)::

    .venv/bin/python bench/assess.py --profile quick --workers 2 --repeat 3
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import types

import polars as pl


def _kind() -> pl.Expr:
    return (
        pl.when(pl.col("inflow_increase_pct") > 0).then(pl.lit("stress"))
        .when(pl.col("controller").str.starts_with("policy")).then(pl.lit("learned"))
        .when(pl.col("controller").str.starts_with("plan")).then(pl.lit("plan"))
        .otherwise(pl.lit("model"))
        + pl.when(pl.col("safety_recorded").fill_null(False)).then(pl.lit("+safety")).otherwise(pl.lit(""))
    )


def run_once(args, index: int) -> dict:
    from ecorust.assess import profiles
    from ecorust.assess.pipeline import assess_impact

    workers = args.workers or os.cpu_count() or 1
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="ecorust-bench-assess-") as output:
        started = time.perf_counter()
        assessment = assess_impact(
            args.dataset, output=output, profile=args.profile, workers=workers,
            max_intersections=args.intersections, controllers=args.controller,
        )
        wall = time.perf_counter() - started
        runs = assessment.tables["runs"]
    load_after = os.getloadavg()[0]
    summary = assessment.summary
    stages = dict(summary["stage_s"])
    scenarios = summary["scenarios"]
    controllers = len(summary["controllers"])
    seeds = summary["seeds"]
    mean_sim_s = float(runs["simulate_s"].mean())
    naive_s = scenarios * controllers * seeds * mean_sim_s / workers
    print(f"\n== run {index + 1}: dataset {summary['dataset']}, profile {summary['profile']}, {workers} worker(s), "
          f"{os.cpu_count()} CPU core(s), load average {load_before:.1f} before, {load_after:.1f} after")
    print(f"workload: {summary['intersections']} intersections, {summary['simulations']} simulations "
          f"({summary.get('stress_simulations', 0)} stress), {scenarios} scenarios ({controllers} controllers, "
          f"{seeds} seed(s)), suites {', '.join(summary.get('suites', []))}")
    print(f"{'stage':<22}{'wall (s)':>10}{'share':>9}")
    for name, seconds in stages.items():
        print(f"{name:<22}{seconds:>10.1f}{seconds / wall:>9.1%}")
    print(f"{'total':<22}{wall:>10.1f}")
    print(f"estimate printed {summary['estimated_s']:.0f} s; actual {wall:.0f} s; actual / estimate = "
          f"{wall / summary['estimated_s']:.2f}")
    settings = summary["profile_settings"]
    shape = types.SimpleNamespace(warmup_steps=settings["warmup_steps"], horizon_steps=settings["horizon_steps"])
    modelled = [
        profiles.run_cost_s(shape, profiles.Run(
            hour=row["hour"], controller=row["controller"], penetration=row["penetration"],
            inflow_increase_pct=row["inflow_increase_pct"], replicate=0, score=True,
            safety=bool(row["safety_recorded"]),
        ), row.get("vehicle_steps_expected"))
        for row in runs.select("hour", "controller", "penetration", "inflow_increase_pct", "safety_recorded",
                               pl.col("vehicle_steps_expected") if "vehicle_steps_expected" in runs.columns
                               else pl.lit(None, dtype=pl.Float64).alias("vehicle_steps_expected")).iter_rows(named=True)
    ]
    per_kind = runs.with_columns(kind=_kind(), modelled=pl.Series(modelled, dtype=pl.Float64)).group_by("kind").agg(
        runs=pl.len(), cpu_s=pl.col("cpu_s").mean(), sumo_s=pl.col("simulate_s").mean(), score_s=pl.col("score_s").mean(),
        model=pl.col("modelled").mean(),
    ).sort("kind")
    # The cost model of each run as the printed estimate priced it (its predicted vehicle-steps).
    print(f"{'run kind':<16}{'runs':>6}{'CPU s/run':>11}{'cost model':>12}")
    for row in per_kind.iter_rows(named=True):
        print(f"{row['kind']:<16}{row['runs']:>6}{row['cpu_s']:>11.2f}{row['model']:>12.2f}")
    print(f"worker CPU total {runs['cpu_s'].sum():.0f} s; {scenarios / wall:.2f} scenarios/s vs "
          f"{scenarios / naive_s:.2f} for re-simulating every scenario ({naive_s / wall:.1f}×)")
    curve = pl.DataFrame(summary["adoption_curve"])
    print(curve.select([c for c in curve.columns if c in ("penetration", "effectiveness", "effectiveness_low",
                                                           "effectiveness_high", "co2_saved_t_per_year")]))
    return {"wall_s": wall, "estimate_s": summary["estimated_s"], "load": (load_before + load_after) / 2}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="smoke", choices=("smoke", "quick", "full", "study-faithful"))
    parser.add_argument("--dataset", default="sample-city")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--intersections", type=int, default=None)
    parser.add_argument("--controller", action="append", default=None)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    results = [run_once(args, index) for index in range(args.repeat)]
    print("\nrun  wall (min)  estimate (min)  actual/estimate  mean load")
    for index, result in enumerate(results, 1):
        print(f"{index:>3}  {result['wall_s'] / 60:>10.1f}  {result['estimate_s'] / 60:>14.1f}  "
              f"{result['wall_s'] / result['estimate_s']:>15.2f}  {result['load']:>9.1f}")


if __name__ == "__main__":
    main()
