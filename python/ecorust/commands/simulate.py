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
    parser.add_argument("--controller", default="human", help="human, glosa[:SETTINGS], plan[:SETTINGS], brisk[:accel=A], anticipate[:SETTINGS], random[:SEED], policy:PATH, policy:auto (default human)")
    parser.add_argument("--penetration", type=float, default=0.0, help="share of eco-driving vehicles, 0–1 (default 0)")
    parser.add_argument("--hour", default="peak", help="peak (8.4%% of AADT), offpeak (5.5%%) or a share (default peak)")
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds 0..N-1 (default 5)")
    parser.add_argument("--horizon", type=int, default=1500, help="measured steps of 0.5 s after 50 warm-up steps (default 1500)")
    parser.add_argument("--network", choices=("auto", "ecorust", "intersectionzoo"), default="auto",
                        help="auto: IntersectionZoo's net.net.xml when present, else build one (default auto)")
    parser.add_argument("--suite", action="append", metavar="SUITE",
                        help="emission suite (repeatable; the same trajectories are re-scored under each): neuralmoves "
                             "(default), study, study-nofloor, hbefa4, intersectionzoo:PATH or a .safetensors file")
    parser.add_argument("--idm", default=None, metavar="SOURCE",
                        help="human-driver IDM parameters: posterior (default: the study's calibrated posterior), "
                             "literature, intersectionzoo, a folder written by `ecorust calibrate-idm`, or a CSV")
    parser.add_argument("--ceiling", action="store_true",
                        help="also run the signal-free ceiling (human drivers, each signal group held green), the per-vehicle "
                             "optimum on the human runs (ecorust.control.optimum) and, for a "
                             "controller other than human, the human baseline: prints E and the ceiling per suite")
    parser.add_argument("--no-safety", action="store_true", help="skip SUMO's SSM device (faster)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default min(seeds, CPU count))")
    parser.add_argument("--output", required=True, help="output folder")
    parser.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from pathlib import Path

    import polars as pl
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ecorust.commands._common import console, err_console
    from ecorust.emissions import load_suite
    from ecorust.exceptions import ConfigError
    from ecorust.sumo import dataset_scenario, run_many
    from ecorust.sumo.vehicles import load_idm_distribution

    if args.seeds < 1:
        raise ConfigError(f"--seeds must be ≥ 1, got `{args.seeds}`")
    hour: str | float = args.hour
    try:
        hour = float(args.hour)
    except ValueError:
        pass
    suites = [load_suite(name) for name in (args.suite or ["neuralmoves"])]
    names = args.suite or ["neuralmoves"]
    if args.idm is not None:
        load_idm_distribution(args.idm)  # a bad source fails here, not in every worker
    scenario = dataset_scenario(
        args.dataset, args.intersection, hour=hour, penetration=args.penetration, network=args.network,
        horizon_steps=args.horizon, idm_source=args.idm,
    )
    workers = args.workers or min(args.seeds, os.cpu_count() or 1)
    seeds = list(range(args.seeds))
    tasks = [(scenario, args.controller, seed) for seed in seeds]
    baseline_needed = args.ceiling and args.controller != "human"
    if baseline_needed:
        tasks += [(scenario, "human", seed) for seed in seeds]
    with Progress(
        TextColumn("[bold]simulate[/] {task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err_console,
    ) as progress:
        task = progress.add_task(f"{scenario.key} · {args.controller}", total=len(tasks))
        # Always in worker processes: a SUMO crash is recorded for its run and the rest continue.
        results = run_many(tasks, workers=workers, isolate=True, safety=not args.no_safety, suite=names[0],
                           on_result=lambda _: progress.advance(task))
    from ecorust.sumo.compare import ceiling_summary, effect_summary, rescore
    from ecorust.sumo.output import write_results

    output = Path(args.output)
    summary = write_results(results[: len(seeds)], output)
    scores = rescore(results, suites)
    if scores.height:
        scores.write_parquet(output / "suites.parquet")
    from rich.table import Table

    table = Table(title=f"{scenario.key} · {args.controller} · {len(seeds)} seeds (mean)")
    table.add_column("metric")
    table.add_column("value", justify="right")
    shown = ("throughput_vph", "delay_s", "stops", "travel_time_s", "queue_ratio_max", "upstream_wait_s",
             "ttc_min_s", "ttc_severe", "vehicles_demanded", "vehicles_never_inserted", "backlog_share")
    for name in shown:
        if name in summary.columns:
            table.add_row(name, f"{summary[name].mean():.3f}")
    mine = scores.filter(pl.col("controller") == args.controller) if scores.height else scores
    for name in names:
        values = mine.filter(pl.col("suite") == name)["co2_g_per_vehicle"] if mine.height else []
        if len(values):
            table.add_row(f"co2_g_per_vehicle ({name})", f"{values.mean():.2f}")
    console.print(table)
    flagged = [result for result in results[: len(seeds)] if not result.failed and result.metrics.get("backlog_flagged")]
    if flagged:
        console.print(f"[yellow]{len(flagged)} of {len(seeds)} runs flagged: insertion backlog above the documented share "
                      f"(seeds {', '.join(str(result.seed) for result in flagged)}; see ecorust.sumo.backlog)[/]")
    if args.ceiling:
        from ecorust.sumo.ceiling import signal_free_ceiling

        human = [result for result in results if result.controller == "human"][: len(seeds)]
        with console.status("signal-free ceiling runs"):
            ceiling = signal_free_ceiling(scenario, seeds, suites=names, workers=workers, signal_results=human)
        ceiling.write_parquet(output / "ceiling.parquet")
        view = Table(title=f"{scenario.key}: E of {args.controller} and the signal-free ceiling (95 % interval over seeds)")
        for column in ("suite", "condition", "E %", "ceiling %"):
            view.add_column(column, justify="left" if column in ("suite", "condition") else "right")
        effects = effect_summary(scores, args.controller) if args.controller != "human" else None
        for row in ceiling_summary(ceiling).iter_rows(named=True):
            e_text = "—"
            if effects is not None:
                match = effects.filter((pl.col("suite") == row["suite"]) & (pl.col("condition") == row["condition"]))
                if match.height:
                    e = match.row(0, named=True)
                    e_text = f"{e['e_pct']:.1f} [{e['e_low_pct']:.1f}, {e['e_high_pct']:.1f}]"
            view.add_row(row["suite"], row["condition"], e_text,
                         f"{row['ceiling_pct']:.1f} [{row['ceiling_low_pct']:.1f}, {row['ceiling_high_pct']:.1f}]")
        console.print(view)
        from ecorust.control.optimum import optimum_summary, per_vehicle_optimum

        frames = []
        for name in names:
            for result in human:
                if not result.failed:
                    frame = per_vehicle_optimum(result, name)
                    if frame.height:
                        frames.append(frame.with_columns(suite=pl.lit(name), seed=pl.lit(int(result.seed))))
        if frames:
            optimum = pl.concat(frames, how="diagonal_relaxed")
            optimum.write_parquet(output / "optimum.parquet")
            best = Table(title="Per-vehicle optimum on the human runs (same crossing times, perfect knowledge; "
                               "ecorust.control.optimum; 20 °C, grade 0)")
            for column in ("suite", "vehicles", "DP saving % of CO2/veh", "best-known saving %", "DP beats own profile",
                           "DP stops"):
                best.add_column(column, justify="right")
            for (name,), part in optimum.group_by("suite", maintain_order=True):
                row = optimum_summary(part)
                best.add_row(str(name), str(row["vehicles"]), f"{row['saving_pct']:.1f}", f"{row['saving_best_pct']:.1f}",
                             f"{100 * row['dp_better_share']:.0f}%", f"{100 * row['share_stop']:.0f}%")
            console.print(best)
    failed = sum(result.failed for result in results)
    console.print(f"wrote {args.output} ({failed} failed)")
    return 0 if all(not result.failed for result in results) else 1
