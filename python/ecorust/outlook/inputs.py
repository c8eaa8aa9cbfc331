"""The outlook's input tables: VMT projection by powertrain, life-cycle intensities, national factors.

Every table is read from CSV or Parquet and validated; a bad table raises :class:`DataError`
naming the file, the column and the (0-based data) row. Columns and units:

- **VMT projection** — ``year`` (integer), ``powertrain`` (``ice``, ``hybrid``, ``electric``:
  the powertrain variants ``ecorust assess`` scores, :data:`ecorust.scenarios.POWERTRAIN_MIX`),
  ``vmt_share`` (fraction of the year's light-duty vehicle-miles, 0–1). Every listed year needs
  a row for every powertrain, and a year's shares sum to 1 (± :data:`SHARE_TOLERANCE`). The
  listed years are *anchor years*: they must cover the first and the last year of the period
  (2024 and 2050 by default); a year between two anchors gets the shares linearly interpolated
  between them (:func:`fleet_by_year`), which keeps each year's sum at 1. Anchors outside the
  period only serve that interpolation.
- **Life-cycle intensities** — ``powertrain``, ``gco2_per_km`` (g CO2-eq per vehicle-km, life
  cycle: vehicle production, fuel or electricity production, use; ≥ 0), ``source`` (text,
  not empty); optional ``use_phase_share`` (fraction of ``gco2_per_km`` that scales with the
  energy the vehicle uses, 0–1; default 1, the study's reading that the eco-driving benefit
  applies to the whole life-cycle intensity).
- **National factors** — ``factor``, ``value`` (fraction), optional ``low``/``high`` (fraction),
  ``source``; the factors of :data:`NATIONAL_FACTORS`.
- **Country shares** (user-supplied; none is shipped) — ``country``, ``co2_share`` (fraction of
  world CO2, 0–1), optional ``source``.

The defaults in ``data/outlook/`` are documented scenarios built from public headline figures
(``data/outlook/README.md`` gives the derivation, ``data/README.md`` a source line per number).
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from ecorust.exceptions import ConfigError, DataError
from ecorust.scenarios import POWERTRAIN_MIX
from ecorust.tables import read_table, require_columns

__all__ = [
    "DEFAULT_PROJECTIONS",
    "NATIONAL_FACTORS",
    "PERIOD",
    "POWERTRAINS",
    "SHARE_TOLERANCE",
    "OutlookInputs",
    "default_inputs",
    "fleet_by_year",
    "outlook_data_dir",
    "read_country_shares",
    "read_intensities",
    "read_national_factors",
    "read_vmt_projection",
]

log = logging.getLogger(__name__)

POWERTRAINS: tuple[str, ...] = tuple(POWERTRAIN_MIX)
"""The powertrains of the outlook: those ``ecorust assess`` scores (``ice``, ``hybrid``, ``electric``)."""

PERIOD: tuple[int, int] = (2024, 2050)
"""First and last year of the outlook (inclusive), the study's period."""

SHARE_TOLERANCE = 1e-6
"""How far a year's VMT shares may sum from 1."""

NATIONAL_FACTORS: tuple[str, ...] = (
    "transport_share_of_us_ghg",
    "land_transport_share",
    "intersection_driving_share",
    "us_share_of_world_co2",
)
"""The factors of the national chain, in the order they multiply (the benefit comes from the assessment)."""

DEFAULT_PROJECTIONS: tuple[str, ...] = ("aeo2023-headline-low", "aeo2023-headline-high")
"""The shipped VMT projections (files ``data/outlook/vmt_projection_<name>.csv``)."""


def outlook_data_dir() -> Path:
    """The folder of the shipped outlook tables (``data/outlook`` of the embedded data)."""
    from ecorust.datasets.resources import data_path

    return data_path("outlook")


def _read(path: str | os.PathLike[str], what: str) -> tuple[pl.DataFrame, str]:
    """The table at ``path`` (:func:`ecorust.tables.read_table`) and its name for messages."""
    return read_table(path, what, infer_schema_length=None), str(Path(path))


def _fail_first(bad: pl.Series, what: str, source: str, column: str, problem: Callable[[int], str]) -> None:
    """Raise :class:`DataError` at the first row where ``bad`` holds, naming table, column and row."""
    if bool(bad.any()):
        row = int(bad.arg_true()[0])
        raise DataError(f"{what} `{source}`, column `{column}`, row {row}: {problem(row)}")


def _numeric(frame: pl.DataFrame, column: str, dtype: pl.DataType, source: str, what: str) -> pl.Series:
    """``frame[column]`` cast to ``dtype``; the first row that is not a number names itself."""
    series = frame[column]
    cast = series.cast(dtype, strict=False)
    bad = (cast.is_null() & series.is_not_null()) | series.is_null()
    if dtype.is_float():
        bad = bad | cast.is_nan().fill_null(False)
    kind = "whole number" if dtype.is_integer() else "number"
    _fail_first(bad, what, source, column, lambda row: f"`{series[row]}` is not a {kind}")
    return cast


def _powertrain(frame: pl.DataFrame, source: str, what: str) -> pl.Series:
    series = frame["powertrain"].cast(pl.String).str.strip_chars().str.to_lowercase()
    unknown = ~series.is_in(list(POWERTRAINS)) | series.is_null()
    allowed = ", ".join(f"`{name}`" for name in POWERTRAINS)
    _fail_first(unknown, what, source, "powertrain",
                lambda row: f"unknown powertrain `{frame['powertrain'][row]}`; allowed: {allowed}")
    return series


def _check_period(period: tuple[int, int]) -> tuple[int, int]:
    first, last = int(period[0]), int(period[1])
    if first > last:
        raise ConfigError(f"outlook period `{first}–{last}`: the first year must not be after the last")
    return first, last


def read_vmt_projection(
    path: str | os.PathLike[str] | pl.DataFrame, *, period: tuple[int, int] = PERIOD, source: str | None = None
) -> pl.DataFrame:
    """Read and validate a VMT projection by powertrain (anchor years).

    Parameters
    ----------
    path
        CSV/Parquet file, or a Polars frame (then ``source`` names it in messages).
    period
        First and last year (inclusive) the anchors must cover.
    source
        Name used in error messages for a frame.

    Returns
    -------
    polars.DataFrame
        ``year`` (Int64), ``powertrain``, ``vmt_share`` (Float64), sorted; only the anchor rows.

    Raises
    ------
    DataError
        Missing column; a year or share that is not a number; an unknown powertrain; a share
        outside 0–1; a (year, powertrain) pair listed twice; a year without every powertrain; a
        year whose shares do not sum to 1; anchors that do not cover ``period``.

    Examples
    --------
    >>> table = pl.DataFrame({"year": [2024, 2024, 2024], "powertrain": ["ice", "hybrid", "electric"],
    ...                       "vmt_share": [0.5, 0.3, 0.3]})
    >>> read_vmt_projection(table, period=(2024, 2024), source="mine.csv")
    Traceback (most recent call last):
    ...
    ecorust.exceptions.DataError: VMT projection `mine.csv`, column `vmt_share`, year 2024 (rows 0–2): the shares sum to 1.1, not 1
    """
    what = "VMT projection"
    first, last = _check_period(period)
    if isinstance(path, pl.DataFrame):
        frame, source = path, source or "(table)"
    else:
        frame, source = _read(path, what)
    require_columns(frame, ["year", "powertrain", "vmt_share"], what, source)
    if frame.height == 0:
        raise DataError(f"{what} `{source}` has no rows")
    frame = frame.with_row_index("_row").with_columns(
        year=_numeric(frame, "year", pl.Int64, source, what),
        vmt_share=_numeric(frame, "vmt_share", pl.Float64, source, what),
        powertrain=_powertrain(frame, source, what),
    )
    outside = (frame["vmt_share"] < 0) | (frame["vmt_share"] > 1)
    _fail_first(outside, what, source, "vmt_share", lambda row: f"share `{frame['vmt_share'][row]:g}` is outside 0–1")
    duplicated = frame.select("year", "powertrain").is_duplicated()
    if bool(duplicated.any()):
        row = int(duplicated.arg_true()[-1])
        raise DataError(
            f"{what} `{source}`, column `powertrain`, row {row}: year {frame['year'][row]} lists "
            f"`{frame['powertrain'][row]}` twice"
        )
    for (year,), group in frame.group_by(["year"], maintain_order=True):
        rows = group["_row"].to_list()
        absent = [name for name in POWERTRAINS if name not in group["powertrain"].to_list()]
        if absent:
            raise DataError(
                f"{what} `{source}`, column `powertrain`, year {year} (row {rows[0]}): no row for "
                f"{', '.join(f'`{name}`' for name in absent)}; every year needs {', '.join(POWERTRAINS)}"
            )
        total = float(group["vmt_share"].sum())
        if abs(total - 1) > SHARE_TOLERANCE:
            raise DataError(
                f"{what} `{source}`, column `vmt_share`, year {year} (rows {min(rows)}–{max(rows)}): "
                f"the shares sum to {total:.6g}, not 1"
            )
    years = sorted(frame["year"].unique().to_list())
    if years[0] > first or years[-1] < last:
        raise DataError(
            f"{what} `{source}`, column `year`: the anchor years {years[0]}–{years[-1]} do not cover the period "
            f"{first}–{last}; give a row set for a year ≤ {first} and one for a year ≥ {last} "
            "(years between anchors are interpolated linearly)"
        )
    return frame.select("year", "powertrain", "vmt_share").sort("year", "powertrain")


def fleet_by_year(projection: pl.DataFrame, period: tuple[int, int] = PERIOD) -> pl.DataFrame:
    """VMT shares for every year of ``period``, linear between the anchor years.

    Parameters
    ----------
    projection
        A validated projection (:func:`read_vmt_projection`).
    period
        First and last year (inclusive).

    Returns
    -------
    polars.DataFrame
        ``year``, ``powertrain``, ``vmt_share``, ``anchor`` (whether the year is listed in the
        input), one row per year × powertrain; each year's shares sum to 1.

    Examples
    --------
    >>> anchors = pl.DataFrame({"year": [2020] * 3 + [2030] * 3, "powertrain": ["ice", "hybrid", "electric"] * 2,
    ...                         "vmt_share": [1.0, 0.0, 0.0, 0.6, 0.2, 0.2]})
    >>> fleet = fleet_by_year(anchors, period=(2025, 2025))
    >>> dict(zip(fleet["powertrain"], fleet["vmt_share"].round(6)))
    {'electric': 0.1, 'hybrid': 0.1, 'ice': 0.8}
    """
    first, last = _check_period(period)
    anchors = sorted(projection["year"].unique().to_list())
    years = list(range(first, last + 1))
    rows = []
    for powertrain in POWERTRAINS:
        part = projection.filter(pl.col("powertrain") == powertrain).sort("year")
        xs, ys = part["year"].to_list(), part["vmt_share"].to_list()
        for year in years:
            rows.append((year, powertrain, _interpolate(xs, ys, year), year in anchors))
    return pl.DataFrame(
        rows, schema={"year": pl.Int64, "powertrain": pl.String, "vmt_share": pl.Float64, "anchor": pl.Boolean},
        orient="row",
    ).sort("year", "powertrain")


def _interpolate(xs: list[int], ys: list[float], x: int) -> float:
    """Linear interpolation on sorted anchors ``xs`` (``x`` lies within them: validated)."""
    for index in range(len(xs) - 1):
        if xs[index] <= x <= xs[index + 1]:
            span = xs[index + 1] - xs[index]
            weight = 0.0 if span == 0 else (x - xs[index]) / span
            return ys[index] + weight * (ys[index + 1] - ys[index])
    return ys[0] if x <= xs[0] else ys[-1]


def read_intensities(
    path: str | os.PathLike[str] | pl.DataFrame, *, source: str | None = None
) -> pl.DataFrame:
    """Read and validate life-cycle CO2 intensities per powertrain.

    Parameters
    ----------
    path
        CSV/Parquet file, or a Polars frame (``source`` names it in messages).
    source
        Name used in error messages for a frame.

    Returns
    -------
    polars.DataFrame
        ``powertrain``, ``gco2_per_km``, ``use_phase_share``, ``source``, one row per powertrain.

    Raises
    ------
    DataError
        Missing column; unknown, repeated or absent powertrain; a negative or non-numeric
        intensity; an empty source; a use-phase share outside 0–1.

    Examples
    --------
    >>> table = pl.DataFrame({"powertrain": ["ice", "hybrid", "electric"], "gco2_per_km": [192.0, -1.0, 90.0],
    ...                       "source": ["a", "b", "c"]})
    >>> read_intensities(table, source="mine.csv")
    Traceback (most recent call last):
    ...
    ecorust.exceptions.DataError: intensities `mine.csv`, column `gco2_per_km`, row 1 (powertrain `hybrid`): intensity `-1` g/km is negative
    """
    what = "intensities"
    if isinstance(path, pl.DataFrame):
        frame, source = path, source or "(table)"
    else:
        frame, source = _read(path, what)
    require_columns(frame, ["powertrain", "gco2_per_km", "source"], what, source)
    frame = frame.with_columns(
        powertrain=_powertrain(frame, source, what),
        gco2_per_km=_numeric(frame, "gco2_per_km", pl.Float64, source, what),
        source=frame["source"].cast(pl.String),
    )
    if "use_phase_share" in frame.columns:
        frame = frame.with_columns(use_phase_share=_numeric(frame, "use_phase_share", pl.Float64, source, what))
    else:
        frame = frame.with_columns(use_phase_share=pl.lit(1.0))
    for row, (powertrain, value, text, share) in enumerate(
        frame.select("powertrain", "gco2_per_km", "source", "use_phase_share").iter_rows()
    ):
        where = f"{what} `{source}`, column `{{}}`, row {row} (powertrain `{powertrain}`)"
        if value < 0:
            raise DataError(where.format("gco2_per_km") + f": intensity `{value:g}` g/km is negative")
        if math.isinf(value):
            raise DataError(where.format("gco2_per_km") + ": intensity is infinite")
        if text is None or not text.strip():
            raise DataError(where.format("source") + ": empty; say where the number comes from")
        if not 0 <= share <= 1:
            raise DataError(where.format("use_phase_share") + f": `{share:g}` is outside 0–1")
    duplicated = frame["powertrain"].is_duplicated()
    if bool(duplicated.any()):
        row = int(duplicated.arg_true()[-1])
        raise DataError(f"{what} `{source}`, column `powertrain`, row {row}: `{frame['powertrain'][row]}` is listed twice")
    absent = [name for name in POWERTRAINS if name not in frame["powertrain"].to_list()]
    if absent:
        raise DataError(
            f"{what} `{source}`, column `powertrain`: no row for {', '.join(f'`{name}`' for name in absent)}; "
            f"give one row for each of {', '.join(POWERTRAINS)}"
        )
    return frame.select("powertrain", "gco2_per_km", "use_phase_share", "source").sort("powertrain")


def read_national_factors(
    path: str | os.PathLike[str] | pl.DataFrame, *, source: str | None = None
) -> pl.DataFrame:
    """Read and validate the factors of the national chain.

    Returns
    -------
    polars.DataFrame
        ``factor``, ``value``, ``low``, ``high`` (fractions; ``low``/``high`` default to
        ``value``), ``source``, in the order of :data:`NATIONAL_FACTORS`.

    Raises
    ------
    DataError
        Missing column or factor, unknown or repeated factor, a value outside 0–1, ``low`` >
        ``value`` or ``value`` > ``high``, an empty source.
    """
    what = "national factors"
    if isinstance(path, pl.DataFrame):
        frame, source = path, source or "(table)"
    else:
        frame, source = _read(path, what)
    require_columns(frame, ["factor", "value", "source"], what, source)
    frame = frame.with_columns(
        factor=frame["factor"].cast(pl.String).str.strip_chars(),
        value=_numeric(frame, "value", pl.Float64, source, what),
        source=frame["source"].cast(pl.String),
    )
    for bound in ("low", "high"):
        if bound in frame.columns:
            frame = frame.with_columns(pl.col(bound).cast(pl.Float64, strict=False).fill_null(pl.col("value")))
        else:
            frame = frame.with_columns(pl.col("value").alias(bound))
    for row, (factor, value, low, high, text) in enumerate(
        frame.select("factor", "value", "low", "high", "source").iter_rows()
    ):
        where = f"{what} `{source}`, row {row} (factor `{factor}`)"
        if factor not in NATIONAL_FACTORS:
            raise DataError(
                f"{what} `{source}`, column `factor`, row {row}: unknown factor `{factor}`; "
                f"allowed: {', '.join(f'`{name}`' for name in NATIONAL_FACTORS)}"
            )
        for column, number in (("value", value), ("low", low), ("high", high)):
            if not 0 <= number <= 1:
                raise DataError(f"{where}, column `{column}`: `{number:g}` is outside 0–1 (give fractions: 0.29 = 29 %)")
        if not low <= value <= high:
            raise DataError(f"{where}, columns `low`/`value`/`high`: need low ≤ value ≤ high, got {low:g}, {value:g}, {high:g}")
        if text is None or not text.strip():
            raise DataError(f"{where}, column `source`: empty; say where the number comes from")
    duplicated = frame["factor"].is_duplicated()
    if bool(duplicated.any()):
        row = int(duplicated.arg_true()[-1])
        raise DataError(f"{what} `{source}`, column `factor`, row {row}: `{frame['factor'][row]}` is listed twice")
    absent = [name for name in NATIONAL_FACTORS if name not in frame["factor"].to_list()]
    if absent:
        raise DataError(f"{what} `{source}`, column `factor`: missing {', '.join(f'`{name}`' for name in absent)}")
    order = pl.DataFrame({"factor": list(NATIONAL_FACTORS), "_order": list(range(len(NATIONAL_FACTORS)))})
    return frame.join(order, on="factor").sort("_order").select("factor", "value", "low", "high", "source")


def read_country_shares(
    path: str | os.PathLike[str] | pl.DataFrame, *, source: str | None = None
) -> pl.DataFrame:
    """Read and validate a user-supplied table of national shares of world CO2.

    Returns
    -------
    polars.DataFrame
        ``country``, ``co2_share`` (fraction), ``source`` (the file when the table has none).

    Raises
    ------
    DataError
        Missing column, empty country, a share that is not a number or is outside 0–1, a
        repeated country.
    """
    what = "country shares"
    if isinstance(path, pl.DataFrame):
        frame, source = path, source or "(table)"
    else:
        frame, source = _read(path, what)
    require_columns(frame, ["country", "co2_share"], what, source)
    frame = frame.with_columns(
        country=frame["country"].cast(pl.String).str.strip_chars(),
        co2_share=_numeric(frame, "co2_share", pl.Float64, source, what),
    )
    if "source" not in frame.columns:
        frame = frame.with_columns(source=pl.lit(f"user-supplied ({source})"))
    for row, (country, share) in enumerate(frame.select("country", "co2_share").iter_rows()):
        if country is None or not country:
            raise DataError(f"{what} `{source}`, column `country`, row {row}: empty")
        if not 0 <= share <= 1:
            raise DataError(f"{what} `{source}`, column `co2_share`, row {row} (country `{country}`): "
                            f"`{share:g}` is outside 0–1 (give fractions: 0.0017 = 0.17 %)")
    duplicated = frame["country"].is_duplicated()
    if bool(duplicated.any()):
        row = int(duplicated.arg_true()[-1])
        raise DataError(f"{what} `{source}`, column `country`, row {row}: `{frame['country'][row]}` is listed twice")
    return frame.select("country", "co2_share", pl.col("source").cast(pl.String))


@dataclass(frozen=True)
class OutlookInputs:
    """The validated inputs of one outlook, and which of them are the shipped defaults.

    Attributes
    ----------
    projections
        Projection name → validated anchor table (:func:`read_vmt_projection`).
    intensities
        Validated intensities (:func:`read_intensities`).
    national
        Validated national factors (:func:`read_national_factors`).
    countries
        Country shares (:func:`read_country_shares`) or ``None`` (none shipped).
    defaults
        Names of the inputs that are shipped defaults (``vmt_projection``, ``intensities``,
        ``national_factors``).
    sources
        Input name → file it was read from.
    """

    projections: dict[str, pl.DataFrame]
    intensities: pl.DataFrame
    national: pl.DataFrame
    countries: pl.DataFrame | None
    defaults: tuple[str, ...]
    sources: dict[str, str]


def default_inputs(
    vmt_projection: str | os.PathLike[str] | list[str | os.PathLike[str]] | None = None,
    intensities: str | os.PathLike[str] | None = None,
    national_factors: str | os.PathLike[str] | None = None,
    country_shares: str | os.PathLike[str] | None = None,
    *,
    period: tuple[int, int] = PERIOD,
) -> OutlookInputs:
    """Read the user's tables where given, the shipped defaults elsewhere.

    Parameters
    ----------
    vmt_projection
        One file or several (each a named projection: its file stem); default the shipped
        :data:`DEFAULT_PROJECTIONS` (the low and high EIA AEO2023 headline cases).
    intensities, national_factors
        Files; default the shipped ``data/outlook/intensities_default.csv`` and
        ``national_factors_study.csv``.
    country_shares
        File of national CO2 shares; none is shipped (``None``: no comparison country).
    period
        Outlook period.

    Returns
    -------
    OutlookInputs

    Raises
    ------
    DataError
        A table is invalid (or a shipped one is missing).
    """
    root = outlook_data_dir()
    defaults: list[str] = []
    sources: dict[str, str] = {}
    if vmt_projection is None:
        files = [root / f"vmt_projection_{name}.csv" for name in DEFAULT_PROJECTIONS]
        defaults.append("vmt_projection")
    else:
        files = [Path(p) for p in (vmt_projection if isinstance(vmt_projection, (list, tuple)) else [vmt_projection])]
    projections: dict[str, pl.DataFrame] = {}
    for file in files:
        name = file.stem.removeprefix("vmt_projection_")
        if name in projections:
            raise ConfigError(f"two VMT projections are named `{name}` (the file stem); rename one")
        projections[name] = read_vmt_projection(file, period=period)
        sources[f"vmt_projection:{name}"] = str(file)
    if intensities is None:
        intensities = root / "intensities_default.csv"
        defaults.append("intensities")
    if national_factors is None:
        national_factors = root / "national_factors_study.csv"
        defaults.append("national_factors")
    sources["intensities"] = str(intensities)
    sources["national_factors"] = str(national_factors)
    countries = None
    if country_shares is not None:
        countries = read_country_shares(country_shares)
        sources["country_shares"] = str(country_shares)
    return OutlookInputs(
        projections=projections,
        intensities=read_intensities(intensities),
        national=read_national_factors(national_factors),
        countries=countries,
        defaults=tuple(defaults),
        sources=sources,
    )
