"""``ecorust calibrate-idm``: Bayesian IDM calibration from trajectories (argument parsing only)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ecorust.commands._common import float_tuple


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``ecorust calibrate-idm``."""
    parser = subparsers.add_parser(
        "calibrate-idm",
        help="calibrate IDM drivers per vehicle class from leader–follower trajectories",
        description=(
            "Hierarchical Bayesian IDM calibration (Zhang & Sun 2022) with numpyro NUTS. Writes car.csv "
            "(and tru.csv, bus.csv for heavy vehicles) with columns mu_0..mu_4 = v0, s0, T, a, b, one row "
            "per sampled driver, plus drivers.csv and summary.json. Input schema: see "
            "ecorust.calibration.trajectories (frame, vehicle_id, leader_id, position_m, speed_mps, length_m)."
        ),
    )
    parser.add_argument("--trajectories", type=Path, required=True, help="trajectory CSV or Parquet")
    parser.add_argument("--format", choices=("ecorust", "citysim"), default="ecorust", help="input columns (default ecorust)")
    parser.add_argument("--output", type=Path, required=True, help="folder for the IDM parameter files")
    parser.add_argument("--frame-rate", type=float, help="frames per second when the input has no time_s column")
    parser.add_argument("--step-frames", type=int, default=1, help="use every N-th frame (CitySim 30 fps: 15 → 0.5 s)")
    parser.add_argument("--heavy-length", type=float, default=7.0, help="length (m) from which an unlabelled vehicle is heavy")
    parser.add_argument("--min-observations", type=int, default=20, help="drop drivers with fewer observations")
    parser.add_argument("--warmup", type=int, default=500, help="NUTS warm-up iterations per chain")
    parser.add_argument("--samples", type=int, default=500, help="posterior draws per chain")
    parser.add_argument("--chains", type=int, default=1, help="NUTS chains")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampler and of the driver draws")
    parser.add_argument("--drivers", type=int, default=2000, help="rows (sampled drivers) per parameter file")
    parser.add_argument("--prior-median", type=float_tuple(5, "v0,s0,T,a,b"), help="prior median of v0,s0,T,a,b (default 15,2,1.5,1,1.5)")
    parser.add_argument("--write-pairs", type=Path, help="also write the converted leader–follower table (CSV)")
    parser.set_defaults(handler=_calibrate)


def _calibrate(args: argparse.Namespace) -> int:
    from rich.table import Table

    from ecorust.calibration import (
        CalibrationConfig,
        build_observations,
        calibrate_idm,
        convert_citysim,
        write_idm_params,
    )
    from ecorust.commands._common import check_input_file, check_output_path, console
    from ecorust.tables import read_table

    check_input_file(args.trajectories, "--trajectories")
    check_output_path(args.output, "--output", directory=True)
    if args.write_pairs is not None:
        check_output_path(args.write_pairs, "--write-pairs", suffixes=(".csv",))
    table = read_table(args.trajectories, "trajectory file")
    if args.format == "citysim":
        table = convert_citysim(table)
    if args.write_pairs is not None:
        table.write_csv(args.write_pairs)
    observations = build_observations(
        table, frame_rate_hz=args.frame_rate, step_frames=args.step_frames,
        heavy_length_m=args.heavy_length, min_observations=args.min_observations,
    )
    settings = {"num_warmup": args.warmup, "num_samples": args.samples, "num_chains": args.chains, "seed": args.seed}
    if args.prior_median is not None:
        settings["prior_median"] = args.prior_median
    config = CalibrationConfig(**settings)
    posteriors = {}
    for vehicle_class, data in observations.items():
        if data.drivers < 2:
            console.print(f"[yellow]skipping class {vehicle_class}: {data.drivers} driver (need ≥ 2)[/]")
            continue
        with console.status(f"sampling {vehicle_class}: {data.drivers} drivers, {len(data)} observations"):
            posteriors[vehicle_class] = calibrate_idm(data, config)
    if not posteriors:
        from ecorust.exceptions import DataError

        raise DataError(f"no vehicle class in `{args.trajectories}` has two or more drivers to calibrate")
    written = write_idm_params(posteriors, args.output, drivers=args.drivers, seed=args.seed, source=args.trajectories)
    for vehicle_class, posterior in posteriors.items():
        summary = posterior.population_summary()
        view = Table(title=f"{vehicle_class}: population median θ (95% credible interval), {posterior.driver_ids.size} drivers")
        for column in ("parameter", "unit", "median", "95% interval", "n_eff"):
            view.add_column(column)
        for row in summary.iter_rows(named=True):
            view.add_row(
                row["parameter"], row["unit"], f"{row['median']:.3f}",
                f"[{row['median_lower']:.3f}, {row['median_upper']:.3f}]", f"{row['n_eff']:.0f}",
            )
        console.print(view)
        console.print(f"→ {', '.join(str(path) for path in written[vehicle_class])}")
    return 0
