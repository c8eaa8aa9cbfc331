"""``ecorust score``: CO2 of trajectories under emission conditions (argument parsing only)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``score`` command."""
    parser = subparsers.add_parser(
        "score",
        help="score trajectories into grams of CO2 with an emission model suite",
        description=(
            "Score a trajectory table (one row per vehicle-step) with the Rust emission engine. "
            "Without --conditions one default condition is used: 20 °C, 50 %% relative humidity."
        ),
    )
    parser.add_argument("--trajectories", type=Path, required=True, help="trajectory table (Parquet or CSV)")
    parser.add_argument("--suite", default="neuralmoves",
                        help="neuralmoves (default), intersectionzoo:PATH, or an ecorust .safetensors suite")
    parser.add_argument("--conditions", type=Path, default=None,
                        help="condition table (CSV/Parquet: condition,temperature_c,humidity_pct); "
                             "default: one condition `default` at 20 °C, 50 %%")
    parser.add_argument("--mode", choices=("exact", "lut"), default="exact",
                        help="exact float32 forward pass, or lut (study rounding, cached tables)")
    parser.add_argument("--by", action="append", default=[], metavar="COLUMN",
                        help="sum per group of this column (repeatable); default: one row per step")
    parser.add_argument("--dt", type=float, default=0.5, help="seconds per sample (default 0.5)")
    parser.add_argument("--threads", type=int, default=None, help="worker threads (default: all CPUs)")
    parser.add_argument("--idle-floor", type=float, default=None,
                        help="idle floor in g/s for intersectionzoo:PATH suites (default: the MOVES idle rate of each "
                             "cohort, the study's max(NN, idle); 0 for no floor)")
    parser.add_argument("--clip", action="store_true",
                        help="clip speed/accel/grade beyond physical limits (100 m/s, 15 m/s², 30 %%) with a "
                             "warning instead of refusing the file")
    parser.add_argument("--output", type=Path, required=True, help="output table (Parquet or CSV)")
    parser.set_defaults(handler=_score)


def _score(args: argparse.Namespace) -> int:
    import time

    import polars as pl
    from rich.table import Table

    from ecorust.commands._common import check_output_path, console
    from ecorust.emissions import load_suite
    from ecorust.tables import read_table
    from ecorust.emissions.io import (
        check_trajectories,
        read_conditions,
        score_trajectories,
        write_table,
    )

    check_output_path(args.output, "--output", suffixes=(".parquet", ".pq", ".csv"))
    trajectories = check_trajectories(read_table(args.trajectories, "trajectory table"), args.trajectories, clip=args.clip)
    conditions = read_conditions(args.conditions) if args.conditions is not None else None
    suite = load_suite(args.suite, idle_floor=args.idle_floor)
    started = time.perf_counter()
    scored = score_trajectories(trajectories, suite, conditions, mode=args.mode, by=args.by or None,
                                dt=args.dt, threads=args.threads)
    elapsed = time.perf_counter() - started
    write_table(scored, args.output)

    vehicles = trajectories["vehicle_id"].n_unique() if "vehicle_id" in trajectories.columns else None
    summary = scored.group_by("condition", maintain_order=True).agg(pl.col("co2_g").sum().alias("total"))
    table = Table(title=f"CO2 of {args.trajectories} — suite `{suite.name}`, mode `{args.mode}`, dt {args.dt:g} s")
    table.add_column("condition")
    table.add_column("total CO2 (kg)", justify="right")
    table.add_column("per vehicle (g)", justify="right")
    table.add_column("mean rate (g/s)", justify="right")
    for row in summary.iter_rows(named=True):
        total = float(row["total"])
        table.add_row(
            str(row["condition"]),
            f"{total / 1000:.3f}",
            f"{total / vehicles:.1f}" if vehicles else "–",
            f"{total / (trajectories.height * args.dt):.3f}" if trajectories.height else "–",
        )
    console.print(table)
    rate = trajectories.height * summary.height / elapsed if elapsed > 0 else float("inf")
    console.print(
        f"{trajectories.height:,} vehicle-steps × {summary.height} condition(s)"
        + (f", {vehicles:,} vehicles" if vehicles else "")
        + f" scored in {elapsed:.3f} s ({rate:,.0f} samples/s); wrote {scored.height:,} rows to {args.output}",
        highlight=False,
    )
    return 0
