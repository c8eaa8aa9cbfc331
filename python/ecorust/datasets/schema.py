"""The approach table: column schema, IntersectionZoo column mapping and validation (DESIGN §3).

One row per intersection approach. Column names follow IntersectionZoo's ``summary.csv`` so its
datasets load directly (two of its names differ and are renamed on load: ``lane`` →
``approach`` and ``raw_AADT_per_lane`` → ``aadt_per_lane``; its pandas index column
``Unnamed: 0`` is dropped).

=====================  ========  =======================================================
column                 dtype     meaning, unit and allowed values
=====================  ========  =======================================================
``city``               String    city name (filled from ``dataset.toml`` when absent)
``intersection_id``    Int64 or  intersection identifier (integers stay Int64, any other
                       String    identifier is kept as String); never null
``approach``           String    approach letter (``A`` … ``Z``, IntersectionZoo uses A–F)
``num_lane``           Int32     lanes toward the intersection, 0 – 12; 0 = outgoing-only leg
``slope``              Float64   rise/run toward the stop line, −0.3 – 0.3 (0 when absent)
``lane_length``        Float64   m, > 0; values above 750 m are capped at 750 m (DESIGN §4)
``speed_limit``        Float64   m/s, > 0 and ≤ 45
``aadt_per_lane``      Float64   veh/day/lane, 0 – 500,000, and × ``num_lane`` ≤ 500,000
                                 (``ecorust.flow.MAX_PLAUSIBLE_AADT``); null before imputation
``latitude``           Float64   degrees, −90 – 90, may be null
``longitude``          Float64   degrees, −180 – 180, may be null
``signal_time_ratio``  Float64   green/cycle of the approach, 0 – 1
``phase_count``        Int32     signal phases serving the approach, 0 – 8 (0 = no data)
=====================  ========  =======================================================

Further columns (e.g. the ``imputed_*`` flags of ``ecorust osm``) are kept as they are, after
the schema columns.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import polars as pl

from ecorust.exceptions import DataError, EcorustWarning
from ecorust.flow import MAX_PLAUSIBLE_AADT

__all__ = [
    "APPROACH_COLUMNS",
    "INTERSECTIONZOO_RENAMES",
    "LANE_LENGTH_CAP_M",
    "Column",
    "InvalidRowsWarning",
    "normalise_approach_table",
    "validate_approaches",
]

logger = logging.getLogger(__name__)

#: Longest modeled lane (m); longer approaches are capped (DESIGN §4).
LANE_LENGTH_CAP_M = 750.0

#: IntersectionZoo ``summary.csv`` names that differ from ours.
INTERSECTIONZOO_RENAMES = {"lane": "approach", "raw_AADT_per_lane": "aadt_per_lane"}


class InvalidRowsWarning(EcorustWarning):
    """Rows of an approach table were skipped because they were invalid (``skip_invalid=True``)."""


@dataclass(frozen=True)
class Column:
    """One column of the approach table.

    Parameters
    ----------
    name
        Column name.
    dtype
        Polars dtype after loading (``intersection_id`` may also be String).
    required
        Whether the input must have the column; optional columns get ``default``.
    nullable
        Whether null values are allowed.
    default
        Value of an absent optional column (``None``: null).
    minimum, maximum
        Allowed closed range of the values, ``None`` for no bound.
    description
        Meaning and unit.
    """

    name: str
    dtype: type[pl.DataType] | pl.DataType
    required: bool
    nullable: bool
    default: object = None
    minimum: float | None = None
    maximum: float | None = None
    description: str = ""


#: The columns of the approach table, in canonical order.
APPROACH_COLUMNS: tuple[Column, ...] = (
    Column("city", pl.String, required=False, nullable=False, description="city name"),
    Column("intersection_id", pl.Int64, required=True, nullable=False, description="intersection identifier"),
    Column("approach", pl.String, required=True, nullable=False, description="approach letter A..Z"),
    Column("num_lane", pl.Int32, required=True, nullable=False, minimum=0, maximum=12,
           description="lanes toward the intersection (0 = outgoing-only leg)"),
    Column("slope", pl.Float64, required=False, nullable=False, default=0.0, minimum=-0.3, maximum=0.3,
           description="rise/run toward the stop line"),
    Column("lane_length", pl.Float64, required=True, nullable=False, minimum=1e-9,
           description="lane length (m), capped at 750"),
    Column("speed_limit", pl.Float64, required=True, nullable=False, minimum=1e-9, maximum=45.0,
           description="speed limit (m/s)"),
    Column("aadt_per_lane", pl.Float64, required=False, nullable=True, minimum=0.0,
           description="AADT per lane (veh/day/lane), null before imputation; the approach's AADT "
                       "(× num_lane) at most ecorust.flow.MAX_PLAUSIBLE_AADT"),
    Column("latitude", pl.Float64, required=False, nullable=True, minimum=-90.0, maximum=90.0,
           description="latitude (degrees)"),
    Column("longitude", pl.Float64, required=False, nullable=True, minimum=-180.0, maximum=180.0,
           description="longitude (degrees)"),
    Column("signal_time_ratio", pl.Float64, required=True, nullable=False, minimum=0.0, maximum=1.0,
           description="green time / cycle time"),
    Column("phase_count", pl.Int32, required=True, nullable=False, minimum=0, maximum=8,
           description="signal phases serving the approach (0 = no data)"),
)

_BY_NAME = {column.name: column for column in APPROACH_COLUMNS}


def _row_label(frame: pl.DataFrame, row: int) -> str:
    """``row 17 (intersection_id `3`, approach `B`)``: 0-based data row of the input."""
    details = []
    for name in ("intersection_id", "approach"):
        if name in frame.columns:
            details.append(f"{name} `{frame[name][row]}`")
    return f"row {row}" + (f" ({', '.join(details)})" if details else "")


def _fail(source: str, message: str) -> DataError:
    return DataError(f"approach table `{source}`: {message}")


def normalise_approach_table(frame: pl.DataFrame, *, source: str, city: str | None = None) -> pl.DataFrame:
    """Rename IntersectionZoo columns, add optional columns and cast to the schema dtypes.

    Parameters
    ----------
    frame
        The table as read from CSV/Parquet.
    source
        Where it came from (file name), for error messages.
    city
        City name used when the table has no ``city`` column.

    Returns
    -------
    polars.DataFrame
        The schema columns in canonical order, then any extra columns.

    Raises
    ------
    DataError
        A required column is missing, or a column cannot be cast to its dtype (the message names
        the column and the first row that fails).
    """
    frame = frame.drop([name for name in ("Unnamed: 0", "") if name in frame.columns])
    renames = {old: new for old, new in INTERSECTIONZOO_RENAMES.items() if old in frame.columns and new not in frame.columns}
    frame = frame.rename(renames)
    missing = [column.name for column in APPROACH_COLUMNS if column.required and column.name not in frame.columns]
    if missing:
        raise _fail(
            source,
            f"missing column(s) {', '.join(f'`{name}`' for name in missing)}; "
            f"required: {', '.join(f'`{c.name}`' for c in APPROACH_COLUMNS if c.required)} "
            f"(IntersectionZoo names `lane` and `raw_AADT_per_lane` are accepted)",
        )
    additions = []
    for column in APPROACH_COLUMNS:
        if column.name in frame.columns:
            continue
        if column.name == "city":
            additions.append(pl.lit(city or "unknown", dtype=pl.String).alias("city"))
        else:
            if column.default is not None:
                logger.info("approach table `%s`: no `%s` column; using %r", source, column.name, column.default)
            dtype = column.dtype
            additions.append(pl.lit(column.default, dtype=dtype).alias(column.name))
    if additions:
        frame = frame.with_columns(additions)
    casts = []
    for column in APPROACH_COLUMNS:
        series = frame[column.name]
        if column.name == "intersection_id":
            casts.append(_cast_identifier(series, source))
            continue
        if column.name in ("city", "approach"):
            casts.append(series.cast(pl.String))
            continue
        casts.append(_cast_numeric(series, column, source))
    extras = [name for name in frame.columns if name not in _BY_NAME]
    return pl.DataFrame(casts).with_columns(frame.select(extras)) if extras else pl.DataFrame(casts)


def _cast_identifier(series: pl.Series, source: str) -> pl.Series:
    if series.dtype.is_integer():
        return series.cast(pl.Int64)
    if series.dtype.is_float():
        finite = series.is_null() | series.is_finite()
        if not bool(finite.all()):
            row = int((~finite).arg_max())
            raise _fail(source, f"column `{series.name}` row {row}: `{series[row]}` is not an identifier")
        integral = series.is_null() | ((series == series.round(0)) & (series.abs() < 2.0**63))
        if bool(integral.all()):
            return series.cast(pl.Int64)
    if series.dtype == pl.String:
        # Integers written as text become Int64 only when the text round-trips (keeps `007`).
        as_int = series.cast(pl.Int64, strict=False)
        if bool((as_int.cast(pl.String) == series).fill_null(True).all()) and as_int.null_count() == series.null_count():
            return as_int
        return series
    return series.cast(pl.String)


def _cast_numeric(series: pl.Series, column: Column, source: str) -> pl.Series:
    target = column.dtype
    if series.dtype == pl.String or series.dtype == pl.Null:
        converted = series.cast(pl.Float64, strict=False)
        bad = converted.is_null() & series.is_not_null()
        if bool(bad.any()):
            row = int(bad.arg_max())  # first True
            raise _fail(source, f"column `{column.name}` row {row}: `{series[row]}` is not a number")
        series = converted
    if not series.dtype.is_numeric() and series.dtype != pl.Boolean:
        raise _fail(source, f"column `{column.name}` has dtype {series.dtype}; a number is required")
    if target in (pl.Int32, pl.Int64):
        as_float = series.cast(pl.Float64)
        fractional = as_float.is_not_null() & (as_float.is_nan() | (as_float != as_float.round(0)))
        if bool(fractional.any()):
            row = int(fractional.arg_max())
            raise _fail(source, f"column `{column.name}` row {row}: `{series[row]}` is not an integer")
        return as_float.cast(target, strict=False).alias(column.name)
    return series.cast(pl.Float64).alias(column.name)


def validate_approaches(
    frame: pl.DataFrame,
    *,
    source: str = "<table>",
    skip_invalid: bool = False,
) -> pl.DataFrame:
    """Check a normalised approach table value by value and cap lane lengths at 750 m.

    Parameters
    ----------
    frame
        Output of :func:`normalise_approach_table`.
    source
        Where the table came from, for messages.
    skip_invalid
        Drop every intersection that has an invalid row (with an :class:`InvalidRowsWarning`)
        instead of raising.

    Returns
    -------
    polars.DataFrame
        The valid table with ``lane_length`` capped at :data:`LANE_LENGTH_CAP_M`.

    Raises
    ------
    DataError
        Naming the column, the first offending row (0-based, with its intersection and
        approach), the value, what is allowed, and how many rows fail.

    Examples
    --------
    >>> import polars as pl
    >>> from ecorust.datasets.schema import normalise_approach_table, validate_approaches
    >>> table = pl.DataFrame({"intersection_id": [1, 1], "approach": ["A", "B"], "num_lane": [2, 0],
    ...     "lane_length": [300.0, 900.0], "speed_limit": [13.4, 13.4],
    ...     "signal_time_ratio": [0.5, 0.0], "phase_count": [2, 0]})
    >>> validate_approaches(normalise_approach_table(table, source="demo"))["lane_length"].to_list()
    [300.0, 750.0]
    """
    if frame.height == 0:
        raise DataError(f"approach table {source}: no rows (only a header?); give one row per approach")
    problems: list[tuple[str, pl.Series, str]] = []
    for column in APPROACH_COLUMNS:
        series = frame[column.name]
        if not column.nullable:
            problems.append((column.name, series.is_null(), "a value (null is not allowed)"))
        if series.dtype.is_float():
            problems.append((column.name, series.is_nan() | series.is_infinite(), "a finite number"))
        if column.minimum is not None or column.maximum is not None:
            low = -float("inf") if column.minimum is None else column.minimum
            high = float("inf") if column.maximum is None else column.maximum
            outside = series.is_not_null() & ~series.cast(pl.Float64).is_between(low, high)
            if series.dtype.is_float():
                outside = outside & series.is_finite()
            allowed = _range_text(column)
            problems.append((column.name, outside, allowed))
    approach = frame["approach"]
    problems.append(
        ("approach", approach.is_not_null() & ~approach.str.contains(r"^[A-Z]$"), "one letter A..Z")
    )
    # The same plausibility rule as `ecorust impute`: one approach (a directed edge) carries at most
    # MAX_PLAUSIBLE_AADT veh/day in all its lanes together.
    approach_aadt = frame["aadt_per_lane"].cast(pl.Float64) * frame["num_lane"].cast(pl.Float64).clip(lower_bound=1.0)
    problems.append(
        ("aadt_per_lane", approach_aadt.is_finite() & (approach_aadt > MAX_PLAUSIBLE_AADT),
         f"aadt_per_lane × num_lane ≤ {MAX_PLAUSIBLE_AADT:,.0f} veh/day per approach (ecorust.flow.MAX_PLAUSIBLE_AADT)")
    )
    duplicated = frame.select(pl.struct("intersection_id", "approach").is_duplicated()).to_series()
    problems.append(("approach", duplicated, "one row per (intersection_id, approach)"))

    invalid = pl.Series("invalid", [False] * frame.height)
    messages = []
    for name, mask, allowed in problems:
        mask = mask.fill_null(False)
        count = int(mask.sum())
        if count == 0:
            continue
        row = int(mask.arg_max())
        messages.append(
            f"column `{name}` {_row_label(frame, row)}: value `{frame[name][row]}` is invalid; "
            f"allowed: {allowed} ({count} row(s) fail)"
        )
        invalid = invalid | mask
    if messages:
        if not skip_invalid:
            raise _fail(source, "; ".join(messages))
        bad_ids = frame.filter(invalid)["intersection_id"].unique()
        kept = frame.filter(~pl.col("intersection_id").is_in(bad_ids.implode()))
        warnings.warn(
            f"approach table `{source}`: skipped {bad_ids.len()} intersection(s) "
            f"({frame.height - kept.height} rows) with invalid rows: {messages[0]}",
            InvalidRowsWarning,
            stacklevel=3,
        )
        frame = kept
    long = frame["lane_length"] > LANE_LENGTH_CAP_M
    if bool(long.any()):
        logger.info(
            "approach table `%s`: capped %d lane length(s) above %g m", source, int(long.sum()), LANE_LENGTH_CAP_M
        )
        frame = frame.with_columns(pl.col("lane_length").clip(upper_bound=LANE_LENGTH_CAP_M))
    return frame


def _range_text(column: Column) -> str:
    if column.name in ("lane_length", "speed_limit") and column.minimum is not None:
        return "> 0" + (f" and ≤ {column.maximum:g}" if column.maximum is not None else "")
    low = "" if column.minimum is None else f"{column.minimum:g}"
    high = "" if column.maximum is None else f"{column.maximum:g}"
    if low and high:
        return f"{low} – {high}"
    return f"≥ {low}" if low else f"≤ {high}"
