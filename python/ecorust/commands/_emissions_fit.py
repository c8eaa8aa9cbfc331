"""``ecorust emissions fit``: train a surrogate suite from an emission table or SUMO's HBEFA classes."""

from __future__ import annotations

import argparse
from pathlib import Path

from ecorust.commands._common import float_tuple


_axis = float_tuple(3, "MIN,MAX,STEP")


def register(emissions_subparsers: argparse._SubParsersAction) -> None:
    """Add ``ecorust emissions fit`` to the ``emissions`` group."""
    parser = emissions_subparsers.add_parser(
        "fit",
        help="fit an MLP surrogate suite (default 5→32→1 tanh) from a table or SUMO emission classes",
        description=(
            "Fit one MLP per (vehicle class, fuel, model year) with torch and write an ecorust safetensors suite "
            "with the held-out MAPE/MAE in its metadata. Sources: --data TABLE with columns speed (m/s), accel (m/s2), "
            "grade (%), temperature (degC), humidity (%), co2 (g/s) [+ vehicle_class, fuel, model_year]; or "
            "--from-sumo CLASS (SUMO emissionsMap grid over speed x accel x slope; HBEFA has no temperature or "
            "humidity input, so those weights are zero and the suite declares it)."
        ),
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", type=Path, help="training table (CSV or Parquet)")
    source.add_argument("--from-sumo", action="append", metavar="CLASS",
                        help="SUMO emission class, e.g. HBEFA4/PC_petrol_Euro-4 (repeatable: one model each)")
    parser.add_argument("--output", type=Path, required=True, help="suite file to write (.safetensors)")
    parser.add_argument("--name", help="suite name (default: the output file name)")
    parser.add_argument("--vehicle-class", type=int, help="MOVES source type id when the source does not say (SUMO: from the class name)")
    parser.add_argument("--fuel", choices=("gas", "diesel"), help="fuel when the source does not say")
    parser.add_argument("--model-year", type=int, help="model year when the source does not say")
    parser.add_argument("--hidden", default="32", help="hidden layer widths, comma-separated (default 32)")
    parser.add_argument("--activation", choices=("tanh", "relu"), default="tanh", help="hidden activation (default tanh)")
    parser.add_argument("--epochs", type=int, default=400, help="training epochs (default 400)")
    parser.add_argument("--batch-size", type=int, default=1024, help="rows per Adam step (default 1024)")
    parser.add_argument("--learning-rate", type=float, default=1e-2, help="initial Adam learning rate (default 0.01)")
    parser.add_argument("--held-out", type=float, default=0.2, help="share of rows held out for the error (default 0.2)")
    parser.add_argument("--idle-floor", type=float, help="idle floor in g/s (default: the smallest source rate)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the split, initialisation and batches")
    parser.add_argument("--speed-grid", type=_axis, default=(0.0, 35.0, 0.5), help="SUMO grid speed MIN,MAX,STEP in m/s")
    parser.add_argument("--accel-grid", type=_axis, default=(-4.0, 3.0, 0.25), help="SUMO grid accel MIN,MAX,STEP in m/s2 (write --accel-grid=-4,3,0.25 for a negative MIN)")
    parser.add_argument("--slope-grid", type=_axis, default=(-5.0, 5.0, 1.0), help="SUMO grid slope MIN,MAX,STEP in degrees (--slope-grid=-5,5,1)")
    parser.add_argument("--write-grid", type=Path, help="also write the training table (CSV)")
    parser.set_defaults(handler=_fit)


def _fit(args: argparse.Namespace) -> int:
    import polars as pl
    from rich.table import Table

    from ecorust.commands._common import check_output_path, console
    from ecorust.emissions.fit import FitConfig, emissions_map_grid, fit_suite, sumo_class_key
    from ecorust.exceptions import ConfigError

    check_output_path(args.output, "--output", suffixes=(".safetensors",))
    if args.write_grid is not None:
        check_output_path(args.write_grid, "--write-grid", suffixes=(".csv",))

    try:
        hidden = tuple(int(item) for item in args.hidden.split(","))
    except ValueError:
        raise ConfigError(f"--hidden `{args.hidden}`: give comma-separated integers, e.g. 32 or 64,64") from None
    config = FitConfig(
        hidden=hidden, activation=args.activation, epochs=args.epochs, batch_size=args.batch_size,
        learning_rate=args.learning_rate, held_out_fraction=args.held_out, idle_floor_g_per_s=args.idle_floor, seed=args.seed,
    )
    config.validate()
    provenance = {}
    if args.data is not None:
        from ecorust.tables import read_table

        table = read_table(args.data, "fit data table")
        source = f"table {args.data.name}"
    else:
        if len(args.from_sumo) > 1 and any(value is not None for value in (args.vehicle_class, args.fuel, args.model_year)):
            raise ConfigError("--vehicle-class/--fuel/--model-year apply to a single --from-sumo class only")
        grids, keys = [], {}
        for emission_class in args.from_sumo:
            klass, fuel, year = sumo_class_key(emission_class)
            key = (args.vehicle_class or klass, args.fuel or fuel, args.model_year or year)
            if key in keys:
                raise ConfigError(f"`{emission_class}` and `{keys[key]}` both map to (vehicle class, fuel, model year) {key}")
            keys[key] = emission_class
            with console.status(f"emissionsMap {emission_class}"):
                grid = emissions_map_grid(emission_class, speed_mps=args.speed_grid, accel_mps2=args.accel_grid, slope_deg=args.slope_grid)
            grids.append(grid.with_columns(
                pl.lit(key[0]).alias("vehicle_class"), pl.lit(key[1]).alias("fuel"), pl.lit(key[2]).alias("model_year"),
                pl.lit(f"SUMO {emission_class} (emissionsMap, eclipse-sumo)").alias("source"),
            ))
        table = pl.concat(grids)
        source = "SUMO emissionsMap " + ", ".join(args.from_sumo)
        provenance = {
            "licence": "SUMO (EPL-2.0 or GPL-2.0-or-later); HBEFA4 emission parameters as shipped by SUMO",
            "grid": f"speed {args.speed_grid} m/s, accel {args.accel_grid} m/s2, slope {args.slope_grid} deg",
        }
    if args.write_grid is not None:
        table.write_csv(args.write_grid)
    name = args.name or args.output.name.split(".")[0]
    with console.status(f"fitting {name}"):
        path, fitted = fit_suite(
            table, args.output, name=name, source=source, config=config,
            vehicle_class=args.vehicle_class, fuel=args.fuel, model_year=args.model_year, provenance=provenance,
        )
    view = Table(title=f"{name}: held-out error")
    for column in ("vehicle class", "fuel", "model year", "MAE (g/s)", "MAPE (%)", "R²", "rows", "climate"):
        view.add_column(column)
    for model in fitted:
        metrics = model.metrics
        view.add_row(str(metrics["vehicle_class"]), metrics["fuel"], str(metrics["model_year"]), f"{metrics['mae_g_per_s']:.4f}",
                     f"{metrics['mape_pct']:.2f}", f"{metrics['r2']:.4f}", str(metrics["training_rows"] + metrics["held_out_rows"]),
                     "yes" if metrics["climate_inputs"] else "no")
    console.print(view)
    console.print(f"wrote {path}")
    return 0
