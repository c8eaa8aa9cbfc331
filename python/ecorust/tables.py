"""Reading the project's input tables: one reader for CSV and Parquet files, one column check.

Every input table of ecorust (approach tables, road graphs and counts, trajectories, emission
conditions, climate and outlook tables) is read here, so that a bad file gives the same
:class:`~ecorust.exceptions.DataError` wherever it is read, naming the file and what it was
meant to be, and a missing column names the column, the required ones and those found.

The file format follows the suffix: ``.csv`` (and ``.txt``, comma-separated) or ``.parquet``
(``.pq``). This module imports nothing else of ecorust but its exceptions, so any module may
use it without an import circle.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import polars as pl

from ecorust.exceptions import DataError

__all__ = ["CSV_SUFFIXES", "PARQUET_SUFFIXES", "read_table", "require_columns"]

#: Suffixes read as comma-separated text.
CSV_SUFFIXES = (".csv", ".txt")
#: Suffixes read as Parquet.
PARQUET_SUFFIXES = (".parquet", ".pq")


def read_table(
    path: str | os.PathLike[str],
    what: str = "table",
    *,
    infer_schema_length: int | None = 10_000,
    schema_overrides: Mapping[str, pl.DataType | type[pl.DataType]] | None = None,
) -> pl.DataFrame:
    """Read a CSV or Parquet table, with errors that name the file.

    Parameters
    ----------
    path
        The file; its suffix chooses the format (:data:`CSV_SUFFIXES`, :data:`PARQUET_SUFFIXES`).
    what
        What the file is, for messages (``"approach table"``, ``"trajectory file"``).
    infer_schema_length
        CSV only: rows scanned to infer column types (``None``: all rows).
    schema_overrides
        CSV only: dtypes of named columns (e.g. ids kept as strings); columns absent from the
        file are ignored.

    Returns
    -------
    polars.DataFrame

    Raises
    ------
    DataError
        The file does not exist, is a folder, has another suffix, or cannot be parsed.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "counts.csv").write_text("edge_id,aadt\\n007,1200\\n")
    >>> read_table(folder / "counts.csv", "count table", schema_overrides={"edge_id": pl.String}).row(0)
    ('007', 1200)
    >>> read_table("no-such-counts.csv", "count table")
    Traceback (most recent call last):
    ...
    ecorust.exceptions.DataError: count table `no-such-counts.csv` does not exist
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(f"{what} `{path}` is a directory; give a CSV or Parquet file")
    if not path.is_file():
        raise DataError(f"{what} `{path}` does not exist")
    suffix = path.suffix.lower()
    try:
        if suffix in PARQUET_SUFFIXES:
            return pl.read_parquet(path)
        if suffix in CSV_SUFFIXES:
            overrides = dict(schema_overrides) if schema_overrides else None
            return pl.read_csv(path, infer_schema_length=infer_schema_length, schema_overrides=overrides)
    except (OSError, pl.exceptions.PolarsError) as error:
        raise DataError(f"{what} `{path}` cannot be read: {error}") from error
    allowed = ", ".join(CSV_SUFFIXES + PARQUET_SUFFIXES)
    raise DataError(f"{what} `{path}`: unsupported file type `{suffix}`; allowed: {allowed}")


def require_columns(
    frame: pl.DataFrame,
    columns: Iterable[str],
    what: str,
    source: str | os.PathLike[str] | None = None,
    *,
    note: str = "",
) -> None:
    """Raise :class:`DataError` naming the ``columns`` that ``frame`` lacks.

    Parameters
    ----------
    frame
        The table read from ``source``.
    columns
        The required column names.
    what
        What the table is, for the message.
    source
        The file the table came from, when it came from one.
    note
        Appended to the message (optional columns, accepted aliases).

    Raises
    ------
    DataError
        ``{what} `{source}`: missing column(s) `a`, `b`; required: ... (found: ...)`` (without
        ``source``: ``{what}: missing ...``).

    Examples
    --------
    >>> require_columns(pl.DataFrame({"edge_id": ["a"]}), ["edge_id", "aadt"], "count table", "counts.csv")
    Traceback (most recent call last):
    ...
    ecorust.exceptions.DataError: count table `counts.csv`: missing column(s) `aadt`; required: `edge_id`, `aadt` (found: `edge_id`)
    """
    columns = list(columns)
    missing = [name for name in columns if name not in frame.columns]
    if missing:
        found = ", ".join(f"`{name}`" for name in frame.columns) or "none"
        where = what if source is None else f"{what} `{source}`"
        raise DataError(
            f"{where}: missing column(s) {', '.join(f'`{name}`' for name in missing)}; "
            f"required: {', '.join(f'`{name}`' for name in columns)}{note} (found: {found})"
        )
