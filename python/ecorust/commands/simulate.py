"""``ecorust simulate``: SUMO runs of one intersection (argument parsing only)."""

from __future__ import annotations

import argparse
import os


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` command."""
    parser = subparsers.add_parser(
        "simulate",
        help="simulate one intersection with a controller (SUMO) and write trajectories and metrics",
        description=(
            "Simulate one intersection of a dataset with SUMO (libsumo) under a controller, over several "
            "seeds, and write trajectories.parquet, metrics.parquet, approaches.parquet, emissions.parquet "
            "(and failures.parquet when a run failed) to --output."
        ),
    )
    parser.add_argument("--dataset", required=True, help="embedded dataset name, IntersectionZoo city folder or approach table")
    parser.add_argument("--intersection", required=True, help="intersection_id to simulate")
    parser.add_argument("--controller", default="human", help="human, glosa, anticipate[:SETTINGS], random[:SEED], policy:PATH, policy:auto (default human)")
    parser.add_argument("--penetration", type=float, default=0.0, help="share of eco-driving vehicles, 0–1 (default 0)")
    parser.add_argument("--hour", default="peak", help="peak (8.4%% of AADT), offpeak (5.5%%) or a share (default peak)")
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds 0..N-1 (default 5)")
    parser.add_argument("--horizon", type=int, default=1500, help="measured steps of 0.5 s after 50 warm-up steps (default 1500)")
    parser.add_argument("--network", choices=("auto", "ecorust", "intersectionzoo"), default="auto",
                        help="auto: IntersectionZoo's net.net.xml when present, else build one (default auto)")
    parser.add_argument("--no-safety", action="store_true", help="skip SUMO's SSM device (faster)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default min(seeds, CPU count))")
    parser.add_argument("--output", required=True, help="output folder")
    parser.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ecorust.commands._common import console, err_console
    from ecorust.exceptions import ConfigError
    from ecorust.sumo import dataset_scenario, run_many

    if args.seeds < 1:
        raise ConfigError(f"--seeds must be ≥ 1, got `{args.seeds}`")
    hour: str | float = args.hour
    try:
        hour = float(args.hour)
    except ValueError:
        pass
    scenario = dataset_scenario(
        args.dataset, args.intersection, hour=hour, penetration=args.penetration, network=args.network,
        horizon_steps=args.horizon,
    )
    workers = args.workers or min(args.seeds, os.cpu_count() or 1)
    tasks = [(scenario, args.controller, seed) for seed in range(args.seeds)]
    with Progress(
        TextColumn("[bold]simulate[/] {task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err_console,
    ) as progress:
        task = progress.add_task(f"{scenario.key} · {args.controller}", total=len(tasks))
        results = run_many(tasks, workers=workers, safety=not args.no_safety,
                           on_result=lambda _: progress.advance(task))
    from ecorust.sumo.output import write_results

    summary = write_results(results, Path(args.output))
    from rich.table import Table

    table = Table(title=f"{scenario.key} · {args.controller} · {len(results)} seeds (mean)")
    table.add_column("metric")
    table.add_column("value", justify="right")
    shown = ("throughput_vph", "delay_s", "stops", "travel_time_s", "queue_ratio_max", "upstream_wait_s",
             "ttc_min_s", "co2_g_per_vehicle__default")
    for name in shown:
        if name in summary.columns:
            table.add_row(name, f"{summary[name].mean():.3f}")
    failed = sum(result.failed for result in results)
    console.print(table)
    console.print(f"wrote {args.output} ({failed} failed)")
    return 0 if all(not result.failed for result in results) else 1
