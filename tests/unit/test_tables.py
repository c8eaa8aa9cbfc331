"""``ecorust.tables``: the one reader of input tables, and its callers' shared messages."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest
from ecorust.exceptions import DataError
from ecorust.tables import read_table, require_columns


def _write(folder: Path, name: str, content: bytes | str | pl.DataFrame) -> Path:
    path = folder / name
    if isinstance(content, pl.DataFrame):
        content.write_parquet(path)
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("missing.csv", None, "road graph `{path}` does not exist"),
        ("folder.csv", "folder", "road graph `{path}` is a directory; give a CSV or Parquet file"),
        ("table.xlsx", "a,b\n1,2\n", "road graph `{path}`: unsupported file type `.xlsx`; allowed: .csv, .txt, .parquet, .pq"),
        ("broken.parquet", b"not parquet", "road graph `{path}` cannot be read: "),
        ("ragged.csv", 'a,b\n1,"2\n', "road graph `{path}` cannot be read: "),
    ],
    ids=["missing", "directory", "suffix", "parquet", "csv"],
)
def test_bad_file_names_file_and_what(tmp_path, name, content, message):
    path = tmp_path / name
    if content == "folder":
        path.mkdir()
    elif content is not None:
        _write(tmp_path, name, content)
    with pytest.raises(DataError) as caught:
        read_table(path, "road graph")
    assert str(caught.value).startswith(message.format(path=path))


def test_csv_and_parquet_read_the_same_frame(tmp_path):
    frame = pl.DataFrame({"edge_id": ["007", "-12"], "aadt": [1200, 800]})
    parquet = _write(tmp_path, "counts.pq", frame)
    csv = _write(tmp_path, "counts.txt", "edge_id,aadt\n007,1200\n-12,800\n")
    assert read_table(parquet).equals(frame)
    # Ids survive as strings only when asked for; other columns keep their inferred dtype.
    assert read_table(csv, schema_overrides={"edge_id": pl.String, "node_id": pl.String}).equals(frame)
    assert read_table(csv)["edge_id"].to_list() == [7, -12]


def test_infer_schema_length_none_reads_a_late_float(tmp_path):
    rows = "\n".join(["1"] * 200 + ["1.5"])
    path = _write(tmp_path, "late.csv", f"value\n{rows}\n")
    assert read_table(path, infer_schema_length=None)["value"].dtype == pl.Float64
    with pytest.raises(DataError, match="late.csv` cannot be read"):
        read_table(path, infer_schema_length=100)


def test_require_columns_names_missing_required_and_found():
    frame = pl.DataFrame({"edge_id": ["a"], "lanes": [2]})
    with pytest.raises(DataError) as caught:
        require_columns(frame, ["edge_id", "aadt"], "count table", "counts.csv", note=" (optional `lanes`)")
    assert str(caught.value) == (
        "count table `counts.csv`: missing column(s) `aadt`; required: `edge_id`, `aadt` (optional `lanes`) "
        "(found: `edge_id`, `lanes`)"
    )
    with pytest.raises(DataError, match=r"^the edge table: missing column\(s\) `x`"):
        require_columns(frame, ["x"], "the edge table")
    require_columns(frame, ["lanes"], "count table")


def _readers():
    from ecorust.datasets.climate import read_climate
    from ecorust.emissions.io import read_conditions
    from ecorust.flow import read_boundary_nodes, read_counts, read_network
    from ecorust.outlook.inputs import read_intensities, read_vmt_projection

    return [
        ("road graph", read_network),
        ("count table", read_counts),
        ("boundary-node file", read_boundary_nodes),
        ("conditions table", read_conditions),
        ("climate table", read_climate),
        ("VMT projection", read_vmt_projection),
        ("intensities", read_intensities),
    ]


@pytest.mark.parametrize("index", range(7))
def test_every_reader_gives_the_same_missing_file_message(tmp_path, index):
    what, reader = _readers()[index]
    path = tmp_path / "absent.csv"
    with pytest.raises(DataError) as caught:
        reader(path)
    assert str(caught.value) == f"{what} `{path}` does not exist"


def test_approach_table_uses_the_shared_reader(tmp_path):
    from ecorust.datasets import load_dataset

    path = _write(tmp_path, "approaches.xlsx", "x")
    with pytest.raises(DataError, match=r"approach table `.*approaches\.xlsx`: unsupported file type `\.xlsx`"):
        load_dataset(path)
