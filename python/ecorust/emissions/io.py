"""File I/O around the scoring API: trajectory and condition tables, scored output.

Tables are Parquet (``.parquet``, ``.pq``) or CSV (``.csv``), chosen by file suffix; they are
read with :func:`ecorust.tables.read_table`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import polars as pl

from ecorust.exceptions import ConfigError, DataError
from ecorust.tables import read_table, require_columns

__all__ = [
    "KEY_COLUMNS",
    "PHYSICAL_LIMITS",
    "check_trajectories",
    "read_conditions",
    "score_trajectories",
    "write_table",
]

logger = logging.getLogger(__name__)

#: Trajectory columns copied to per-row scored output, where present, so rows stay identifiable.
KEY_COLUMNS = ("scenario_key", "vehicle_id", "t")

#: Largest physically possible magnitude of each trajectory quantity, with its unit. A road
#: vehicle does not exceed 100 m/s (360 km/h), a tyre on asphalt cannot transmit more than about
#: 1.5 g (15 m/s²), and no public road is steeper than 30 %; a value beyond these is a unit or
#: data fault, never a vehicle the surrogates could price.
PHYSICAL_LIMITS = {"speed": (100.0, "m/s"), "accel": (15.0, "m/s²"), "grade": (30.0, "%")}


def read_conditions(path: str | Path) -> pl.DataFrame:
    """Read an emission-condition table: ``condition, temperature_c, humidity_pct``.

    Raises
    ------
    DataError
        If the file is unreadable or lacks a column.
    """
    frame = read_table(path, "conditions table")
    require_columns(
        frame, ("condition", "temperature_c", "humidity_pct"), "conditions table", path,
        note=" (`temperature_c` in °C, `humidity_pct` in %)",
    )
    frame = frame.select("condition", "temperature_c", "humidity_pct")
    repeated = frame.with_row_index("row").filter(pl.col("condition").is_duplicated())
    if repeated.height:
        first = repeated.row(0, named=True)
        rows = ", ".join(str(int(row) + 1) for row in repeated["row"].head(5))
        raise DataError(
            f"conditions file `{path}`, column `condition`: id `{first['condition']}` is listed more than "
            f"once (data rows {rows}); each condition id must be unique, or scored rows are labelled alike"
        )
    return frame


def check_trajectories(frame: pl.DataFrame, source: str | Path, clip: bool = False) -> pl.DataFrame:
    """Reject trajectory rows that would give a silently wrong score.

    Two faults are refused: a repeated ``(scenario_key, vehicle_id, t)`` step (it would count the
    same second twice) and a value outside :data:`PHYSICAL_LIMITS` or not finite.

    Parameters
    ----------
    frame
        Trajectory table (DESIGN §3).
    source
        File or description named in error messages.
    clip
        Instead of refusing out-of-range values, clip them to the limits and log a warning
        (non-finite values are refused either way).

    Returns
    -------
    polars.DataFrame
        ``frame`` itself, or its clipped copy.

    Raises
    ------
    DataError
        Naming the file, column and the first offending data row (1-based).

    Examples
    --------
    >>> import polars as pl
    >>> frame = pl.DataFrame({"vehicle_id": ["a", "a"], "t": [0.0, 0.0], "speed": [1.0, 1.0]})
    >>> check_trajectories(frame, "demo.csv")
    Traceback (most recent call last):
    ...
    ecorust.exceptions.DataError: `demo.csv`: vehicle step (vehicle_id `a`, t `0.0`) appears 2 times (first at data row 1); duplicated rows would be scored twice
    """
    if frame.height == 0:
        raise DataError(f"`{source}`: the trajectory table has no rows; nothing to score")
    keys = [name for name in KEY_COLUMNS if name in frame.columns]
    if "vehicle_id" in keys and "t" in keys:
        counted = frame.with_row_index("row").group_by(keys, maintain_order=True).agg(
            pl.len().alias("count"), pl.col("row").first()
        ).filter(pl.col("count") > 1)
        if counted.height:
            first = counted.row(0, named=True)
            where = ", ".join(f"{name} `{first[name]}`" for name in keys)
            raise DataError(
                f"`{source}`: vehicle step ({where}) appears {first['count']} times (first at data row "
                f"{first['row'] + 1}); duplicated rows would be scored twice"
            )
    numeric = {"speed": pl.Float64, "accel": pl.Float64, "grade": pl.Float64, "vehicle_class": pl.Int64,
               "model_year": pl.Int64}
    for column, dtype in numeric.items():
        if column not in frame.columns:
            continue
        cast = frame[column].cast(dtype, strict=False)
        bad = (cast.is_null() & frame[column].is_not_null()) | frame[column].is_null()
        if dtype == pl.Int64 and frame.schema[column].is_float():
            bad = bad | (frame[column] != cast.cast(pl.Float64))
        if bad.any():
            row = int(bad.arg_true()[0])
            kind = "an integer" if dtype == pl.Int64 else "a number"
            raise DataError(
                f"`{source}`, column `{column}`, data row {row + 1}: `{frame[column][row]}` is not {kind} "
                f"({int(bad.sum())} row(s) affected)"
            )
        if frame.schema[column] != dtype:
            frame = frame.with_columns(cast)
    clipped = []
    for column, (limit, unit) in PHYSICAL_LIMITS.items():
        if column not in frame.columns:
            continue
        values = frame[column].cast(pl.Float64)
        bad = (~values.is_finite()) | values.is_null()
        if not clip:
            bad = bad | (values.abs() > limit)
        if bad.any():
            row = int(bad.arg_true()[0])
            raise DataError(
                f"`{source}`, column `{column}`, data row {row + 1}: value `{values[row]}` is not a physical "
                f"{column} (allowed: finite, |{column}| ≤ {limit:g} {unit}); {int(bad.sum())} row(s) affected"
            )
        over = int((values.abs() > limit).sum())
        if over:
            clipped.append(pl.col(column).clip(-limit, limit))
            logger.warning("`%s`: clipped %d value(s) of `%s` to ±%g %s", source, over, column, limit, unit)
    return frame.with_columns(clipped) if clipped else frame


def write_table(frame: pl.DataFrame, path: str | Path) -> Path:
    """Write ``frame`` as Parquet or CSV (by suffix), atomically (temporary file + rename)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".pq", ".csv"):
        raise ConfigError(f"`{path}`: unsupported output format `{suffix}`; allowed: `.parquet`, `.pq`, `.csv`")
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp")
    if suffix == ".csv":
        frame.write_csv(temporary)
    else:
        frame.write_parquet(temporary)
    temporary.replace(path)
    return path


def score_trajectories(
    trajectories: pl.DataFrame,
    suite="neuralmoves",
    conditions: pl.DataFrame | None = None,
    mode: str = "exact",
    by: Sequence[str] | None = None,
    dt: float = 0.5,
    threads: int | None = None,
) -> pl.DataFrame:
    """Score trajectories and keep identifying columns: the table ``ecorust score`` writes.

    Parameters
    ----------
    trajectories
        Trajectory frame (DESIGN §3).
    suite
        A :class:`~ecorust.emissions.Suite` or a name/path for :func:`~ecorust.emissions.load_suite`.
    conditions, mode, by, dt, threads
        As :meth:`ecorust.emissions.Suite.score`.

    Returns
    -------
    polars.DataFrame
        Without ``by``: the trajectory's :data:`KEY_COLUMNS` present, then ``condition`` and
        ``co2_g``, one row per (row, condition). With ``by``: per (group, condition) sums.
    """
    from ecorust.emissions.suite import Suite, load_suite

    if not isinstance(suite, Suite):
        suite = load_suite(suite)
    scored = suite.score(trajectories, conditions, mode=mode, by=list(by) if by else None, dt=dt, threads=threads)
    if by:
        return scored
    keys = [name for name in KEY_COLUMNS if name in trajectories.columns]
    if not keys:
        return scored
    count = scored.height // max(trajectories.height, 1)
    repeated = trajectories.select(keys)[np.repeat(np.arange(trajectories.height), count)]
    return pl.concat([repeated, scored], how="horizontal")
