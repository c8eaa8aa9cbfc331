"""The embedded sample city: reproducible from its seeded script, and shaped as documented."""

from __future__ import annotations

import tomllib
from pathlib import Path

import polars as pl
import pytest

REPO = Path(__file__).resolve().parents[3]
FOLDER = REPO / "data" / "sample-city"


@pytest.fixture(scope="module")
def generated(load_script) -> dict[str, pl.DataFrame]:
    return load_script("make_sample_city").build(20261213)


@pytest.mark.parametrize("name", ["approaches", "road_graph", "aadt_counts", "aadt_truth"])
def test_files_are_what_the_seeded_script_writes(generated, name, tmp_path):
    path = tmp_path / f"{name}.csv"
    generated[name].write_csv(path)
    assert path.read_bytes() == (FOLDER / f"{name}.csv").read_bytes()


def test_shape_follows_the_published_distributions():
    approaches = pl.read_csv(FOLDER / "approaches.csv")
    legs = approaches.group_by("intersection_id").len()["len"]
    assert approaches["intersection_id"].n_unique() == 24
    assert sorted(legs.unique().to_list()) == [3, 4, 5]
    assert (legs == 4).mean() > 0.75
    incoming = approaches.filter(pl.col("num_lane") > 0)
    assert set(incoming["num_lane"].unique()) <= {1, 2, 3, 4, 5, 6}
    assert incoming["lane_length"].max() <= 750
    mph = (incoming["speed_limit"] / 0.44704).round(0).cast(pl.Int64)
    assert set(mph.unique()) <= {20, 25, 30, 35, 40, 45, 50, 55, 65}
    assert mph.mode()[0] == 30 or (mph == 30).sum() >= (mph == 25).sum()
    assert incoming["signal_time_ratio"].is_between(0.1, 0.85).all()
    assert set(incoming["phase_count"].unique()) <= {1, 2, 3}
    assert 0.3 < incoming["aadt_per_lane"].is_null().mean() < 0.7  # a partial count set
    assert (approaches.filter(pl.col("num_lane") == 0).height) == 1  # the one-way outgoing leg


def test_road_graph_conserves_the_true_flows_at_every_junction():
    graph = pl.read_csv(FOLDER / "road_graph.csv").join(pl.read_csv(FOLDER / "aadt_truth.csv"), on="edge_id")
    inflow = graph.group_by(node="to_node").agg(inflow=pl.col("aadt").sum())
    outflow = graph.group_by(node="from_node").agg(outflow=pl.col("aadt").sum())
    junctions = inflow.join(outflow, on="node").filter(pl.col("node").str.starts_with("J"))
    assert junctions.height == 24
    # Flows are rounded to whole vehicles per road: conservation holds to the rounding.
    assert ((junctions["inflow"] - junctions["outflow"]).abs() <= 6).all()


def test_dataset_toml_names_the_city_county_and_provenance():
    meta = tomllib.loads((FOLDER / "dataset.toml").read_text())
    assert meta["county_fips"] == "49035"
    assert "synthetic" in meta["provenance"]
    assert "synthetic" in (FOLDER / "README.md").read_text().lower()
