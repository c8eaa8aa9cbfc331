"""``ecorust assess``: the main job, the city-scale impact assessment (argument parsing only)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``assess`` command."""
    parser = subparsers.add_parser(
        "assess",
        help="impact assessment of eco-driving on a city (the main job)",
        description=(
            "Simulate every simulation key with the baseline and the candidate controllers, score the "
            "trajectories under every emission condition, choose a controller per scenario under the "
            "network constraints, and write tables, figures and an HTML report. With no arguments: the "
            "embedded real city salt-lake-city (40 intersections), quick profile, output ecorust-out/."
        ),
    )
    parser.add_argument("--dataset", default="salt-lake-city",
                        help="embedded dataset name (salt-lake-city: 40 real intersections; sample-city: 24 "
                             "synthetic), IntersectionZoo city folder, or approach table (default: salt-lake-city)")
    parser.add_argument("--output", type=Path, default=Path("ecorust-out"), help="output folder (default: ecorust-out)")
    parser.add_argument("--profile", default="quick", choices=("smoke", "quick", "full", "study-faithful"),
                        help="smoke: 2 intersections, seconds; quick (default): every intersection, 3 seeds; the 40 Salt "
                             "Lake City intersections on 2 cores took 5.0–5.3 min (2026-12-17), 19.4 min on a machine "
                             "whose SUMO runs 5× slower (2026-12-24); full: the study's settings; study-faithful: the study's "
                             "modelling choices (its suite with floor as the default, its IDM posterior, 1,500 steps, 5 seeds)")
    parser.add_argument("--study-faithful", action="store_true", help="same as --profile study-faithful")
    parser.add_argument("--resume", action="store_true", help="keep the finished simulations of an earlier run in --output")
    parser.add_argument("--overwrite", action="store_true",
                        help="write into a non-empty --output folder that ecorust did not write")
    parser.add_argument("--executor", default="local", choices=("local", "ray"), help="local process pool (default) or Ray")
    parser.add_argument("--address", default=None, help="Ray cluster address (with --executor ray; default: a local Ray)")
    parser.add_argument("--workers", type=int, default=None, help="parallel simulations, ≥ 1 (default: CPU count)")
    parser.add_argument("--skip-invalid", action="store_true",
                        help="skip invalid dataset rows with a warning instead of failing")
    parser.add_argument("--controller", action="append", default=None, metavar="NAME",
                        help="candidate controller (repeatable; default: the learned policies π¹, π² selected for some "
                             "partition, plan (full and study-faithful profiles), and glosa)")
    parser.add_argument("--suite", action="append", default=None, metavar="SUITE",
                        help="emission model suite (repeatable; the first is the default, under which the selection is "
                             "made; default: the profile's, quick: neuralmoves, study, hbefa4)")
    parser.add_argument("--constraint-test", default="paired", choices=("paired", "strict"),
                        help="throughput/waiting-time constraints: paired over the common-random-number seeds with a "
                             "tolerance (default) or strict seed means")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per simulation (default: the profile's)")
    parser.add_argument("--intersections", type=int, default=None,
                        help="simulate at most this many intersections (default: the profile's)")
    parser.add_argument("--seed", type=int, default=0, help="base seed")
    parser.add_argument("--queue-statistic", default="mean", choices=("mean", "max"),
                        help="downstream queue ratio compared with τ = 0.3: time mean (default) or maximum over the run")
    parser.add_argument("--adoption", default=None, metavar="LEVELS",
                        help="adoption levels instead of the profile's, comma-separated fractions or percentages "
                             "(e.g. 1.0 or 10,100; default: the profile's, 0.1,0.2,0.5,1)")
    parser.add_argument("--ceiling", action=argparse.BooleanOptionalAction, default=None,
                        help="also run the signal-free ceiling: human drivers with each signal group held green, per "
                             "baseline run (tables ceiling, ceiling_by_intersection; default: on in the full and "
                             "study-faithful profiles, off in quick and smoke, where it adds about half the runs)")
    parser.add_argument("--no-report", action="store_true", help="do not write report.html")
    parser.set_defaults(handler=_assess)


def _levels(text: str | None) -> list[float] | None:
    """``"0.2,1"`` or ``"20,100"`` → ``[0.2, 1.0]`` (values above 1 are percentages)."""
    from ecorust.exceptions import ConfigError

    if text is None:
        return None
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError as error:
        raise ConfigError(f"--adoption must be comma-separated numbers, got `{text}`") from error
    return [value / 100 if value > 1 else value for value in values]


def _percent(value) -> str:
    return "" if value is None else f"{100 * value:.1f}%"


def _interval(row: dict, key: str) -> str:
    """``E [low, high]`` in %, and "n.d." when the interval contains 0 (not distinguishable from 0)."""
    from ecorust.assess.uncertainty import distinguishable

    value, low, high = row.get(key), row.get(f"{key}_low"), row.get(f"{key}_high")
    if value is None:
        return ""
    if low is None or high is None:
        return _percent(value)
    mark = "" if distinguishable(low, high) else " n.d."
    return f"{100 * value:.1f}% [{100 * low:.1f}, {100 * high:.1f}]{mark}"


def _assess(args: argparse.Namespace) -> int:
    import logging
    import time

    from rich.logging import RichHandler
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
    from rich.table import Table

    from ecorust.assess.pipeline import PROFILES, assess_impact
    from ecorust.commands._common import console

    logging.basicConfig(level=logging.WARNING, handlers=[RichHandler(console=console, show_path=False)], force=True)
    profile_name = "study-faithful" if args.study_faithful else args.profile
    profile = PROFILES[profile_name]
    levels = _levels(args.adoption) or profile.penetrations
    console.print(
        f"[bold]ecorust assess[/] dataset [cyan]{args.dataset}[/], profile [cyan]{profile.name}[/] "
        f"({args.seeds or profile.seeds} seed(s), {profile.horizon_steps} steps, adoption "
        f"{', '.join(f'{100 * p:g}%' for p in levels)}), executor {args.executor}, output {args.output}"
    )
    started = time.perf_counter()
    tasks: dict[str, int] = {}
    labels = {"load": "load + impute", "enumerate": "scenarios", "simulate": "simulate + score",
              "analyse": "select + analyse", "report": "report"}
    with Progress(
        TextColumn("{task.description:<18}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        TimeRemainingColumn(), console=console, transient=False,
    ) as bars:
        def progress(stage: str, done: int, total: int) -> None:
            if stage == "plan":  # done = simulations, total = estimated seconds
                bars.console.print(f"{done} simulations: estimated {total / 60:.1f} min")
                return
            if stage.startswith("note:"):
                bars.console.print(f"[yellow]{stage[5:]}[/]")
                return
            if stage not in tasks:
                tasks[stage] = bars.add_task(labels.get(stage, stage), total=total or None)
            bars.update(tasks[stage], completed=done, total=total or None)

        assessment = assess_impact(
            args.dataset, output=args.output, profile=profile_name, executor=args.executor, workers=args.workers,
            address=args.address, resume=args.resume, overwrite=args.overwrite, skip_invalid=args.skip_invalid,
            controllers=args.controller, suite=args.suite, seed=args.seed, seeds=args.seeds,
            max_intersections=args.intersections, report=not args.no_report, queue_statistic=args.queue_statistic,
            constraint_rule=args.constraint_test, ceiling=args.ceiling, adoption=_levels(args.adoption), progress=progress,
        )
    summary = assessment.summary
    annual = "E annual" if summary.get("annual_average") else f"E ({', '.join(summary.get('hours', []))})"
    table = Table(title=f"Regional CO2 reduction E under {summary['suite']} — {summary.get('dataset')} "
                        f"(95 % intervals; n.d. = not distinguishable from 0)")
    columns = ["adoption", annual]
    if summary.get("annual_average"):
        columns += ["E peak", "E off-peak"]
    columns += ["CO2 saved (t/year)", "throughput change", "scenarios adopted"]
    for column in columns:
        table.add_column(column, justify="right")
    for row in summary["adoption_curve"]:
        cells = [f"{100 * row['penetration']:g}%", _interval(row, "effectiveness")]
        if summary.get("annual_average"):
            cells += [_interval(row, "effectiveness_peak"), _interval(row, "effectiveness_off_peak")]
        tonnes = row.get("co2_saved_t_per_year")
        cells.append("" if tonnes is None else f"{tonnes:,.0f} [{row['co2_saved_t_per_year_low']:,.0f}, "
                                                f"{row['co2_saved_t_per_year_high']:,.0f}]")
        cells += [_percent(row.get("throughput_change")), _percent(row.get("adopted_share"))]
        table.add_row(*cells)
    console.print(table)
    if len(summary.get("suites", [])) > 1 and summary.get("suite_effectiveness"):
        suites = Table(title="E under each emission suite (same trajectories, controllers chosen under the default)")
        suites.add_column("adoption", justify="right")
        for name in summary["suites"]:
            suites.add_column(name + (" (default)" if name == summary["suite"] else ""), justify="right")
        by_level: dict[float, dict[str, dict]] = {}
        for row in summary["suite_effectiveness"]:
            by_level.setdefault(row["penetration"], {})[row["suite"]] = row
        for level, rows in sorted(by_level.items()):
            suites.add_row(f"{100 * level:g}%", *[_interval(rows.get(name, {}), "effectiveness") for name in summary["suites"]])
        console.print(suites)
    if summary.get("ceiling"):
        ceiling = Table(title="Signal-free ceiling: CO2 per vehicle the signals cost human drivers (each group held green)")
        for column in ("suite", "ceiling", "g/veh with signals", "g/veh held green", "captured by E"):
            ceiling.add_column(column, justify="right")
        for row in summary["ceiling"]:
            captured = row.get("captured")
            ceiling.add_row(row["suite"] + (" (default)" if row.get("default") else ""), _interval(row, "ceiling"),
                            f"{row['signal_g_per_vehicle']:.1f}", f"{row['free_g_per_vehicle']:.1f}",
                            "" if captured is None else f"{100 * captured:.0f}% at {100 * row['captured_at']:g}%")
        console.print(ceiling)
    choices = ", ".join(f"{row['chosen_controller']}: {row['len']}" for row in summary["choice_counts"])
    console.print(f"inflow margin r = {summary['inflow_margin_pct']:g}% (≥ {100 * summary['compliance_target']:g}% "
                  f"of intersections keep the downstream queue ≤ τ = {summary['tau']:g}); chosen: {choices}")
    rejected = summary.get("constraint_rejections") or []
    if rejected:
        totals = {name: sum(row[name] for row in rejected) for name in ("throughput", "wait", "queue", "candidates")}
        console.print(f"constraints ({summary.get('constraint_rule')} test) rejected, of {totals['candidates']} "
                      f"(scenario, candidate) pairs: throughput {totals['throughput']}, waiting time {totals['wait']}, "
                      f"downstream queue {totals['queue']}")
    if summary.get("simulations_failed"):
        console.print(f"[yellow]{summary['simulations_failed']} simulation(s) failed[/] (see the report)")
    for note in summary.get("notes", []):
        console.print(f"note: {note}")
    console.print(
        f"ran {summary['intersections']} intersections × {len(summary.get('hours', []))} hour(s) × "
        f"{len(summary['adoption_curve'])} adoption level(s), {summary['seeds']} seed(s), "
        f"{summary.get('horizon_s', 0):g} s measured, controllers {', '.join(summary['controllers'])}; "
        f"{summary['simulations']} simulations"
        + (f" + {summary['ceiling_simulations']} held-green (ceiling)" if summary.get("ceiling_simulations") else "")
        + f" ({summary['chunks_resumed']} of {summary['chunks']} chunks resumed); "
        f"estimated {summary['estimated_s'] / 60:.1f} min"
        + (" for the whole plan (resumed chunks included)" if summary["chunks_resumed"] else "")
        + f", actual {(time.perf_counter() - started) / 60:.1f} min"
    )
    headline = max(summary["adoption_curve"], key=lambda row: row["penetration"], default=None)
    if headline is not None:
        console.print(
            f"[bold]headline[/]: at {100 * headline['penetration']:g}% adoption E = {_interval(headline, 'effectiveness')}"
            + (f", {headline['co2_saved_t_per_year']:,.0f} t CO2/year saved at the modelled intersections"
               if headline.get("co2_saved_t_per_year") is not None else "")
            + f" (suite {summary['suite']}, {summary.get('dataset_origin', 'unknown')} intersections)"
        )
    if not args.no_report:
        console.print(f"report: {Path(args.output) / 'report.html'}")
    return 0
