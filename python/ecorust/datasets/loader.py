"""``load_dataset``: embedded datasets, IntersectionZoo city folders and approach tables.

What ``dataset=`` may be (DESIGN §3 "Datasets"):

1. the name of an embedded dataset: a folder ``<name>/`` of the embedded data
   (:func:`ecorust.datasets.resources.data_dir`, the repository's ``data/``) holding
   ``dataset.toml`` and an approach table: ``sample-city`` (synthetic), ``salt-lake-city`` (the
   40 real intersections IntersectionZoo publishes with SUMO networks), ``helsinki`` (OSM);
2. an IntersectionZoo city folder: ``summary.csv`` plus one folder per intersection
   (``<intersection_id>/net.net.xml`` and ``inflows.txt``);
3. a folder with a ``dataset.toml``;
4. a path to an approach table (``.csv`` or ``.parquet``), optionally with a ``dataset.toml``
   beside it.

``dataset.toml`` (every key optional; relative paths are relative to the file)::

    name = "sample-city"           # dataset name (default: folder or file name)
    city = "Sample City"           # city name (fills a missing `city` column)
    origin = "synthetic"           # "real" or "synthetic" (stated in the assess report)
    county_fips = "49035"          # US county for the MOVES default climate
    approaches = "approaches.csv"  # the approach table (default: approaches.parquet/.csv,
                                   #   or summary.csv in an IntersectionZoo folder)
    climate = "climate.csv"        # season,weather,temperature_c,humidity_pct (beats county_fips)
    road_graph = "road_graph.csv"  # road graph for AADT imputation (format: ecorust.flow)
    counts = "counts.csv"          # AADT counts for imputation (format: ecorust.flow)
    licence = "CC0-1.0"
    provenance = "synthetic, scripts/make_sample_city.py --seed 7"

Other keys are kept in :attr:`DatasetInfo.extra`.
"""

from __future__ import annotations

import functools
import logging
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

import polars as pl

from ecorust.datasets.climate import (
    DefaultClimateWarning,
    check_climate,
    climate_table,
    default_climate,
    read_climate,
)
from ecorust.datasets.resources import data_dir
from ecorust.datasets.schema import normalise_approach_table, validate_approaches
from ecorust.exceptions import ConfigError, DataError
from ecorust.tables import read_table

__all__ = ["ORIGINS", "Dataset", "DatasetInfo", "data_dir", "embedded_datasets", "load_dataset"]

logger = logging.getLogger(__name__)

#: County FIPS codes of the cities IntersectionZoo publishes, used when a city folder has no
#: ``dataset.toml`` (the study's cities: Atlanta = Fulton GA, Los Angeles, San Francisco,
#: Salt Lake City = Salt Lake UT).
KNOWN_CITY_COUNTIES: dict[str, str] = {
    "atlanta": "13121",
    "los-angeles": "06037",
    "san-francisco": "06075",
    "salt-lake-city": "49035",
}

#: Values of ``origin`` in ``dataset.toml``.
ORIGINS = ("real", "synthetic")

_KNOWN_KEYS = {"name", "city", "origin", "county_fips", "approaches", "climate", "road_graph", "counts", "licence", "license", "provenance"}


def embedded_datasets() -> list[str]:
    """Names of the embedded datasets (folders of :func:`data_dir` with a ``dataset.toml``)."""
    root = data_dir()
    if not root.is_dir():
        return []
    return sorted(child.name for child in root.iterdir() if (child / "dataset.toml").is_file())


@dataclass(frozen=True)
class DatasetInfo:
    """Metadata of a dataset (from ``dataset.toml``; every field optional).

    Parameters
    ----------
    city
        City name.
    origin
        ``"real"`` (intersections of a real city) or ``"synthetic"`` (generated); ``None`` when
        ``dataset.toml`` does not say (see :attr:`Dataset.origin`).
    county_fips
        Five-digit US county FIPS code used for the default climate.
    climate
        Path of an explicit climate table.
    road_graph, counts
        Paths of the road graph and the AADT counts for imputation.
    licence, provenance
        Where the data come from and under which licence.
    extra
        Any other keys of ``dataset.toml``.
    """

    city: str | None = None
    origin: Literal["real", "synthetic"] | None = None
    county_fips: str | None = None
    climate: Path | None = None
    road_graph: Path | None = None
    counts: Path | None = None
    licence: str | None = None
    provenance: str | None = None
    extra: dict[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class Dataset:
    """A loaded city dataset.

    Parameters
    ----------
    name
        Dataset name.
    kind
        ``"embedded"``, ``"intersectionzoo"``, ``"folder"`` (a folder with ``dataset.toml``) or
        ``"table"``.
    approaches
        The validated approach table (schema in :mod:`ecorust.datasets.schema`).
    info
        Metadata from ``dataset.toml``.
    root
        Folder of the dataset (for IntersectionZoo: the city folder).
    source
        The approach-table file.
    """

    name: str
    kind: Literal["embedded", "intersectionzoo", "folder", "table"]
    approaches: pl.DataFrame
    info: DatasetInfo
    root: Path
    source: Path

    @property
    def origin(self) -> Literal["real", "synthetic", "unknown"]:
        """Whether the intersections are a real city's: ``origin`` of ``dataset.toml``; an
        IntersectionZoo city folder without it is ``"real"`` (the benchmark publishes real
        intersections); otherwise ``"unknown"``."""
        if self.info.origin is not None:
            return self.info.origin
        return "real" if self.kind == "intersectionzoo" else "unknown"

    @property
    def intersection_ids(self) -> pl.Series:
        """Distinct intersection ids, in order of first appearance."""
        return self.approaches["intersection_id"].unique(maintain_order=True)

    def intersection_dir(self, intersection_id: object) -> Path | None:
        """The IntersectionZoo folder of an intersection (``net.net.xml``, ``inflows.txt``), if any."""
        folder = self.root / str(intersection_id)
        return folder if (folder / "net.net.xml").is_file() else None

    @functools.cached_property
    def climate(self) -> pl.DataFrame:
        """Season × weather climate (:mod:`ecorust.datasets.climate`).

        From the ``climate`` table of ``dataset.toml``, else from its ``county_fips``, else from
        the county of a known IntersectionZoo city, else the default climate with a
        :class:`~ecorust.datasets.climate.DefaultClimateWarning`.
        """
        return self._climate_and_source[0]

    @property
    def climate_source(self) -> str:
        """Where :attr:`climate` comes from, in words."""
        return self._climate_and_source[1]

    @functools.cached_property
    def _climate_and_source(self) -> tuple[pl.DataFrame, str]:
        if self.info.climate is not None:
            return read_climate(self.info.climate), f"climate table `{self.info.climate}`"
        county = self.info.county_fips
        if county is None:
            city = (self.info.city or self.name).lower().replace(" ", "-").replace("_", "-")
            county = KNOWN_CITY_COUNTIES.get(city)
        if county is not None:
            return climate_table(county), f"MOVES county meteorology, FIPS {county}"
        warnings.warn(
            f"dataset `{self.name}` has no climate information (no `climate` or `county_fips` in "
            "dataset.toml); using the default climate (mean of all MOVES counties, no snow)",
            DefaultClimateWarning,
            stacklevel=5,  # past the two cached properties, to the caller of `.climate`
        )
        return default_climate(), "default climate (mean of all MOVES counties)"


def _read_toml(path: Path) -> dict[str, object]:
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except UnicodeDecodeError as error:
        raise DataError(
            f"`{path}` is not UTF-8 text (byte {error.start}: {error.reason}); TOML files must be UTF-8"
        ) from None
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise DataError(f"`{path}` cannot be read: {error}") from error


def _info_from_toml(path: Path | None) -> tuple[DatasetInfo, dict[str, object]]:
    if path is None:
        return DatasetInfo(), {}
    raw = _read_toml(path)
    base = path.parent

    def text(key: str) -> str | None:
        value = raw.get(key)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (str, int)):
            raise DataError(f"`{path}`: key `{key}` must be a string, not {type(value).__name__}")
        return str(value)

    def file(key: str) -> Path | None:
        value = text(key)
        if value is None:
            return None
        resolved = (base / value).resolve()
        if not resolved.exists():
            raise DataError(f"`{path}`: `{key}` names `{value}`, which does not exist (looked at `{resolved}`)")
        return resolved

    origin = text("origin")
    if origin is not None and origin not in ORIGINS:
        raise DataError(f"`{path}`: `origin` must be one of {', '.join(f'`{value}`' for value in ORIGINS)}, got `{origin}`")
    county = text("county_fips")
    if county is not None:
        county = county.zfill(5)
    info = DatasetInfo(
        city=text("city"),
        origin=origin,  # type: ignore[arg-type]  # checked against ORIGINS above
        county_fips=county,
        climate=file("climate"),
        road_graph=file("road_graph"),
        counts=file("counts"),
        licence=text("licence") or text("license"),
        provenance=text("provenance"),
        extra={key: value for key, value in raw.items() if key not in _KNOWN_KEYS},
    )
    return info, raw


def _table_in(folder: Path, raw: dict[str, object], toml_path: Path | None) -> Path:
    named = raw.get("approaches")
    if named is not None:
        path = (folder / str(named)).resolve()
        if not path.is_file():
            raise DataError(f"`{toml_path}`: `approaches` names `{named}`, which is not a file (looked at `{path}`)")
        return path
    for candidate in ("approaches.parquet", "approaches.csv", "summary.csv"):
        if (folder / candidate).is_file():
            return folder / candidate
    raise DataError(
        f"dataset folder `{folder}` has no approach table: give `approaches = ...` in dataset.toml "
        "or add approaches.parquet, approaches.csv or summary.csv"
    )


def load_dataset(dataset: str | os.PathLike[str], *, skip_invalid: bool = False) -> Dataset:
    """Load and validate a city dataset.

    Parameters
    ----------
    dataset
        An embedded dataset name (``"sample-city"``), an IntersectionZoo city folder, a folder
        with ``dataset.toml``, or a CSV/Parquet approach table (see the module docstring).
    skip_invalid
        Skip intersections with invalid rows (with a warning) instead of raising.

    Returns
    -------
    Dataset
        The validated approach table with its metadata. For an IntersectionZoo folder, only the
        intersections that have their own folder with ``net.net.xml`` are kept when any has
        (``summary.csv`` lists all 282 Salt Lake City intersections; the published sample holds
        40 folders).

    Raises
    ------
    ConfigError
        The name is neither an existing path nor an embedded dataset.
    DataError
        Unreadable files or invalid rows (the message names file, column and row).

    Examples
    --------
    >>> import polars as pl, tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> pl.DataFrame({"intersection_id": [7, 7], "approach": ["A", "B"], "num_lane": [2, 1],
    ...     "lane_length": [300.0, 200.0], "speed_limit": [13.4, 11.2], "aadt_per_lane": [6000.0, None],
    ...     "signal_time_ratio": [0.5, 0.4], "phase_count": [2, 1]}).write_csv(folder / "approaches.csv")
    >>> data = load_dataset(folder / "approaches.csv")
    >>> data.kind, data.approaches.height, data.approaches["aadt_per_lane"].null_count()
    ('table', 2, 1)
    """
    text = os.fspath(dataset)
    path = Path(text).expanduser()
    kind: Literal["embedded", "intersectionzoo", "folder", "table"]
    if path.exists():
        path = path.resolve()
        if path.is_dir():
            toml_path = path / "dataset.toml" if (path / "dataset.toml").is_file() else None
            info, raw = _info_from_toml(toml_path)
            table = _table_in(path, raw, toml_path)
            kind = "intersectionzoo" if table.name == "summary.csv" else "folder"
            root, name = path, str(raw.get("name") or path.name)
        else:
            toml_path = path.parent / "dataset.toml" if (path.parent / "dataset.toml").is_file() else None
            info, raw = _info_from_toml(toml_path)
            table, kind, root, name = path, "table", path.parent, str(raw.get("name") or path.stem)
    else:
        folder = data_dir() / text
        if os.sep in text or not (folder / "dataset.toml").is_file():
            available = ", ".join(f"`{name}`" for name in embedded_datasets()) or "none found"
            raise ConfigError(
                f"dataset `{text}` is neither an existing file or folder nor an embedded dataset "
                f"(embedded: {available}; looked in `{data_dir()}`)"
            )
        toml_path = folder / "dataset.toml"
        info, raw = _info_from_toml(toml_path)
        table, kind, root, name = _table_in(folder, raw, toml_path), "embedded", folder, str(raw.get("name") or text)

    frame = read_table(table, "approach table", infer_schema_length=None)
    if info.city is None and kind == "intersectionzoo":
        info = DatasetInfo(**{**info.__dict__, "city": root.name})
    approaches = normalise_approach_table(frame, source=str(table), city=info.city or name)
    approaches = validate_approaches(approaches, source=str(table), skip_invalid=skip_invalid)
    if kind == "intersectionzoo":
        approaches = _keep_simulable(approaches, root)
    logger.info("dataset `%s` (%s): %d approaches, %d intersections", name, kind, approaches.height,
                approaches["intersection_id"].n_unique())
    return Dataset(name=name, kind=kind, approaches=approaches, info=info, root=root, source=table)


def _keep_simulable(approaches: pl.DataFrame, root: Path) -> pl.DataFrame:
    ids = approaches["intersection_id"].unique(maintain_order=True).to_list()
    present = [value for value in ids if (root / str(value) / "net.net.xml").is_file()]
    if not present:
        return approaches
    if len(present) < len(ids):
        logger.info(
            "IntersectionZoo folder `%s`: %d of %d intersections have a net.net.xml folder; keeping those",
            root, len(present), len(ids),
        )
    return approaches.filter(pl.col("intersection_id").is_in(present))


def climate_from_frame(frame: pl.DataFrame) -> pl.DataFrame:
    """Validate an in-memory climate table (columns ``season, weather, temperature_c, humidity_pct``)."""
    return check_climate(frame, source="<frame>")
