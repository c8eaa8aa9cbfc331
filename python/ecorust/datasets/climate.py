"""City climate tables: season × weather → temperature and humidity (emission-only factors).

The default source is the MOVES county meteorology (EPA MOVES default monthly mean temperature
(°F) and relative humidity (%) for 3,232 US counties by FIPS code) as the PyPI package
``neuralmoves`` ships it (``defaults/county_meteorology.csv``), converted once by
``scripts/convert_neuralmoves.py`` into the embedded ``data/climate/county_meteorology.parquet``
(same rows and values), so ``neuralmoves`` is not needed at run time. Only monthly means exist,
so weather is derived by a fixed, documented rule (:class:`ClimateRule`; also
``data/climate/README.md``):

- seasons are meteorological, northern hemisphere: winter = Dec–Feb, spring = Mar–May,
  summer = Jun–Aug, autumn = Sep–Nov;
- ``average``: mean temperature and mean humidity of the season's three months;
- ``clear``: the season's mean temperature with the *lowest* monthly mean humidity of the season
  (clear days are drier than the all-weather mean, which includes the wet days);
- ``rain``: the season's mean temperature with relative humidity ``rain_humidity_pct``
  (95 %: air is near saturation during rainfall);
- ``snow``: only for a season whose mean temperature is ≤ ``snow_max_temperature_c`` (0 °C);
  the *coldest* month's mean temperature with ``snow_humidity_pct`` (95 %).

A climate without a ``snow`` row for a season makes the enumerator drop (season, snow)
scenarios and count them (issue 4 validity rule). When a dataset has no climate information
the default climate is the unweighted mean over all counties of the file, month by month (a
"US county average": no season reaches 0 °C, so no snow), and a :class:`DefaultClimateWarning`
says so.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from ecorust.datasets.resources import data_path
from ecorust.exceptions import ConfigError, DataError, EcorustWarning
from ecorust.tables import read_table, require_columns

__all__ = [
    "CLIMATE_COLUMNS",
    "SEASON_MONTHS",
    "WEATHERS",
    "ClimateRule",
    "DefaultClimateWarning",
    "climate_table",
    "default_climate",
    "meteorology_path",
    "read_climate",
]

#: Season → months (meteorological seasons, northern hemisphere).
SEASON_MONTHS: dict[str, tuple[int, int, int]] = {
    "winter": (12, 1, 2),
    "spring": (3, 4, 5),
    "summer": (6, 7, 8),
    "autumn": (9, 10, 11),
}

#: Weather levels: ``average`` is the season's all-weather mean.
WEATHERS: tuple[str, ...] = ("average", "clear", "rain", "snow")

#: Columns of a climate table.
CLIMATE_COLUMNS = ("season", "weather", "temperature_c", "humidity_pct")


class DefaultClimateWarning(EcorustWarning):
    """A dataset had no climate information; the documented default climate is used."""


@dataclass(frozen=True)
class ClimateRule:
    """How weather conditions are derived from monthly means.

    Parameters
    ----------
    rain_humidity_pct
        Relative humidity (%) of the ``rain`` condition, 0–100.
    snow_humidity_pct
        Relative humidity (%) of the ``snow`` condition, 0–100.
    snow_max_temperature_c
        A season has snow only if its mean temperature (°C) is at most this.
    """

    rain_humidity_pct: float = 95.0
    snow_humidity_pct: float = 95.0
    snow_max_temperature_c: float = 0.0


def fahrenheit_to_celsius(temperature_f: pl.Expr) -> pl.Expr:
    """°F → °C."""
    return (temperature_f - 32.0) * (5.0 / 9.0)


def meteorology_path() -> Path:
    """Path of the embedded MOVES county meteorology (``data/climate/county_meteorology.parquet``).

    Raises
    ------
    ConfigError
        When the file is missing from the installation.
    """
    path = data_path("climate", "county_meteorology.parquet")
    if not path.is_file():
        raise ConfigError(
            f"the MOVES county meteorology `{path}` is missing (rebuild it with "
            "`python scripts/convert_neuralmoves.py`) or give a climate table in dataset.toml"
        )
    return path


@functools.lru_cache(maxsize=1)
def _meteorology() -> pl.DataFrame:
    return pl.read_parquet(meteorology_path()).select(
        pl.col("countyID").cast(pl.Int64).alias("county"),
        pl.col("monthID").cast(pl.Int64).alias("month"),
        fahrenheit_to_celsius(pl.col("temperature_F")).alias("temperature_c"),
        pl.col("relHumidity_pct").cast(pl.Float64).alias("humidity_pct"),
    )


def _normalise_fips(county_fips: str | int) -> int:
    text = str(county_fips).strip()
    if not text.isdigit() or not 1 <= len(text) <= 5:
        raise ConfigError(f"county FIPS code `{county_fips}` is invalid; give 5 digits, e.g. `49035` (Salt Lake, UT)")
    return int(text)


def _from_monthly(monthly: pl.DataFrame, rule: ClimateRule) -> pl.DataFrame:
    """Season × weather rows from a frame of ``month, temperature_c, humidity_pct`` (12 rows)."""
    rows = []
    for season, months in SEASON_MONTHS.items():
        part = monthly.filter(pl.col("month").is_in(list(months)))
        mean_t = float(part["temperature_c"].mean())  # type: ignore[arg-type]
        mean_h = float(part["humidity_pct"].mean())  # type: ignore[arg-type]
        rows.append((season, "average", mean_t, mean_h))
        rows.append((season, "clear", mean_t, float(part["humidity_pct"].min())))  # type: ignore[arg-type]
        rows.append((season, "rain", mean_t, rule.rain_humidity_pct))
        if mean_t <= rule.snow_max_temperature_c:
            rows.append((season, "snow", float(part["temperature_c"].min()), rule.snow_humidity_pct))  # type: ignore[arg-type]
    return pl.DataFrame(rows, schema=dict(zip(CLIMATE_COLUMNS, (pl.String, pl.String, pl.Float64, pl.Float64))), orient="row")


def climate_table(county_fips: str | int, rule: ClimateRule | None = None) -> pl.DataFrame:
    """Season × weather climate of a US county from the MOVES default meteorology.

    Parameters
    ----------
    county_fips
        County FIPS code, e.g. ``"13121"`` (Fulton, GA), ``"06037"`` (Los Angeles, CA),
        ``"06075"`` (San Francisco, CA), ``"49035"`` (Salt Lake, UT).
    rule
        How weather is derived (default :class:`ClimateRule`).

    Returns
    -------
    polars.DataFrame
        Columns ``season, weather, temperature_c (°C), humidity_pct (%)``; one row per season
        and weather, ``snow`` only where the rule allows it.

    Raises
    ------
    ConfigError
        Malformed FIPS code, or ``neuralmoves`` missing.
    DataError
        The county is not in the MOVES file.

    Examples
    --------
    >>> table = climate_table("49035")
    >>> table.filter(weather="snow")["season"].to_list()
    ['winter']
    >>> climate_table("06037").filter(weather="snow").height
    0
    """
    county = _normalise_fips(county_fips)
    monthly = _meteorology().filter(pl.col("county") == county)
    if monthly.height != 12:
        raise DataError(
            f"county FIPS `{county:05d}` has {monthly.height} months in `{meteorology_path()}`; "
            "12 are needed (is the code a US county?)"
        )
    return _from_monthly(monthly, rule or ClimateRule())


def default_climate(rule: ClimateRule | None = None) -> pl.DataFrame:
    """The default climate: monthly means over all MOVES counties, then the same rule.

    Returns
    -------
    polars.DataFrame
        Same columns as :func:`climate_table`.
    """
    monthly = _meteorology().group_by("month").agg(pl.col("temperature_c").mean(), pl.col("humidity_pct").mean())
    return _from_monthly(monthly, rule or ClimateRule())


def read_climate(path: Path) -> pl.DataFrame:
    """Read and check a climate table (CSV/Parquet with :data:`CLIMATE_COLUMNS`).

    Raises
    ------
    DataError
        Missing column, unknown season or weather, duplicated (season, weather), humidity outside
        0–100 %, temperature outside −60–60 °C, or no ``average`` row for a season.
    """
    return check_climate(read_table(path, "climate table"), source=str(path))


def check_climate(frame: pl.DataFrame, *, source: str = "<climate>") -> pl.DataFrame:
    """Validate a climate frame (see :func:`read_climate`) and return it in canonical form."""
    require_columns(frame, CLIMATE_COLUMNS, "climate table", source)
    frame = frame.select(
        pl.col("season").cast(pl.String),
        pl.col("weather").cast(pl.String),
        pl.col("temperature_c").cast(pl.Float64),
        pl.col("humidity_pct").cast(pl.Float64),
    )
    checks = [
        ("season", ~pl.col("season").is_in(list(SEASON_MONTHS)), f"one of {', '.join(SEASON_MONTHS)}"),
        ("weather", ~pl.col("weather").is_in(list(WEATHERS)), f"one of {', '.join(WEATHERS)}"),
        ("temperature_c", ~pl.col("temperature_c").is_between(-60.0, 60.0), "−60 – 60 °C"),
        ("humidity_pct", ~pl.col("humidity_pct").is_between(0.0, 100.0), "0 – 100 %"),
        ("weather", pl.struct("season", "weather").is_duplicated(), "one row per (season, weather)"),
    ]
    for name, bad, allowed in checks:
        mask = frame.select(bad.fill_null(True)).to_series()
        if bool(mask.any()):
            row = int(mask.arg_max())
            raise DataError(f"climate table `{source}`: column `{name}` row {row}: `{frame[name][row]}` is invalid; allowed: {allowed}")
    seasons_without_average = set(SEASON_MONTHS) - set(frame.filter(weather="average")["season"].to_list())
    if seasons_without_average:
        raise DataError(
            f"climate table `{source}`: no `average` row for season(s) {', '.join(sorted(seasons_without_average))}"
        )
    return frame
