"""Issue 15: a fuzz harness over every input table.

Each test starts from a valid table, applies one generated fault — a wrong type, NaN/inf, an
out-of-range value, a duplicated row, a dropped column, no rows, a truncated file, a wrong text
encoding — writes it as the user's file, and feeds it to the reader and the first computation
that consumes it. The property: the call either raises a typed :class:`EcorustError` subclass
whose message names the file or a column, or returns a result that passes the table's own
invariants. Any other exception, or a wrong result with no error, fails the test.

The default (``fast``) hypothesis profile keeps the module within about a minute; run
``HYPOTHESIS_PROFILE=slow pytest tests/unit/fuzz`` for more examples.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecorust.exceptions import EcorustError, EcorustWarning

pytestmark = pytest.mark.filterwarnings("ignore::ecorust.exceptions.EcorustWarning")

#: Cell values that break a numeric or identifier column in a CSV.
BAD_CELLS = ["", "nan", "NaN", "inf", "-inf", "abc", "-1", "0", "1e308", "-1e308", "1e20", "2.5", "\u00e9t\u00e9", " "]


def _csv(columns: dict[str, list], rows: list[list[str]]) -> str:
    lines = [",".join(columns)] + [",".join(row) for row in rows]
    return "\n".join(lines) + "\n"


@st.composite
def faulty_file(draw, base: dict[str, list]):
    """Bytes of a CSV file derived from ``base`` (column → values) by one generated fault."""
    names = list(base)
    rows = [[str(base[name][index]) for name in names] for index in range(len(base[names[0]]))]
    fault = draw(st.sampled_from(["cell", "cell", "cell", "drop_column", "duplicate", "empty", "truncate",
                                  "encoding", "swap"]))
    if fault == "cell":
        row = draw(st.integers(0, len(rows) - 1))
        column = draw(st.integers(0, len(names) - 1))
        rows[row][column] = draw(st.sampled_from(BAD_CELLS))
    elif fault == "drop_column":
        drop = draw(st.integers(0, len(names) - 1))
        names = names[:drop] + names[drop + 1:]
        rows = [row[:drop] + row[drop + 1:] for row in rows]
    elif fault == "duplicate":
        row = draw(st.integers(0, len(rows) - 1))
        rows.insert(row, list(rows[row]))
    elif fault == "empty":
        rows = []
    elif fault == "swap":
        first, second = draw(st.integers(0, len(names) - 1)), draw(st.integers(0, len(names) - 1))
        for row in rows:
            row[first], row[second] = row[second], row[first]
    text = _csv(dict.fromkeys(names), rows)
    data = text.encode()
    if fault == "truncate":
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif fault == "encoding":
        cut = draw(st.integers(0, len(data)))
        data = data[:cut] + draw(st.sampled_from([b"\xff\xfe", b"\xe9", b"\x00", b"\xc3"])) + data[cut:]
    return data


def _accept_error(error: EcorustError, path: Path, columns) -> None:
    message = str(error)
    named = path.name in message or any(f"`{name}`" in message for name in columns)
    # A table with nothing usable in it (no rows, or none left after the documented filters).
    empty = any(phrase in message for phrase in ("no rows", "is empty", "left:"))
    assert named or empty, f"{type(error).__name__} names neither the file nor a column: {message}"


FUZZ = settings(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow], deadline=None)


# --- approach table ----------------------------------------------------------------------------

APPROACHES = {
    "city": ["x"] * 4,
    "intersection_id": ["1", "1", "1", "1"],
    "approach": ["A", "B", "C", "D"],
    "num_lane": [2, 1, 2, 0],
    "slope": [0.01, 0.0, -0.02, 0.0],
    "lane_length": [300.0, 200.0, 900.0, 250.0],
    "speed_limit": [13.4, 11.2, 13.4, 13.4],
    "aadt_per_lane": [8000.0, 5000.0, 7000.0, ""],
    "latitude": [40.7] * 4,
    "longitude": [-111.9] * 4,
    "signal_time_ratio": [0.5, 0.4, 0.5, 0.5],
    "phase_count": [2] * 4,
}


@FUZZ
@given(data=faulty_file(APPROACHES))
def test_approach_table(tmp_path_factory, data):
    from ecorust.datasets import load_dataset

    path = tmp_path_factory.mktemp("approaches") / "approaches.csv"
    path.write_bytes(data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", EcorustWarning)
            dataset = load_dataset(path)
    except EcorustError as error:
        _accept_error(error, path, APPROACHES)
        return
    table = dataset.approaches
    assert table.height > 0
    assert (table["num_lane"] >= 0).all()
    assert (table["lane_length"] <= 750.0).all() and (table["lane_length"] > 0).all()
    assert (table["speed_limit"] > 0).all()
    aadt = table["aadt_per_lane"].drop_nulls()
    assert aadt.is_finite().all() and (aadt >= 0).all()
    ratio = table["signal_time_ratio"]
    assert ((ratio >= 0) & (ratio <= 1)).all()


# --- road graph and counts (imputation) ----------------------------------------------------------

GRAPH = {
    "edge_id": ["e1", "e2", "e3", "e4"],
    "from_node": ["a", "b", "b", "c"],
    "to_node": ["b", "c", "d", "d"],
    "lanes": [2, 1, 1, 1],
    "aadt": [1000.0, "", 400.0, ""],
}
COUNTS = {"edge_id": ["e1", "e3"], "aadt": [1000.0, 400.0]}


def _impute_or_error(network: Path, counts: Path | None, columns) -> None:
    from ecorust.flow import impute_flows, read_counts, read_network

    try:
        edges, nodes = read_network(network)
        observed = read_counts(counts) if counts is not None else None
        result = impute_flows(edges, observed, nodes=nodes)
    except EcorustError as error:
        _accept_error(error, counts if counts is not None and counts.name in str(error) else network, columns)
        return
    aadt = result.edges["aadt"].to_numpy()
    assert np.all(np.isfinite(aadt)) and np.all(aadt >= -1e-6)


@FUZZ
@given(data=faulty_file(GRAPH))
def test_road_graph(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("graph")
    (folder / "graph.csv").write_bytes(data)
    _impute_or_error(folder / "graph.csv", None, GRAPH)


@FUZZ
@given(data=faulty_file(COUNTS))
def test_counts(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("counts")
    (folder / "graph.csv").write_text(_csv(GRAPH, [[str(GRAPH[name][index]) for name in GRAPH] for index in range(4)]))
    (folder / "counts.csv").write_bytes(data)
    _impute_or_error(folder / "graph.csv", folder / "counts.csv", {**COUNTS, **GRAPH})


# --- trajectories and conditions (scoring) --------------------------------------------------------

TRAJECTORIES = {
    "vehicle_id": ["a", "a", "a", "b"],
    "t": [0.0, 0.5, 1.0, 0.0],
    "speed": [0.0, 5.0, 10.0, 12.0],
    "accel": [0.0, 1.0, -1.0, 0.0],
    "grade": [0.0, 1.0, -2.0, 0.0],
    "vehicle_class": [21, 21, 21, 31],
    "fuel": ["gas", "gas", "gas", "diesel"],
    "model_year": [2015, 2015, 2015, 2010],
}
CONDITIONS = {"condition": ["cold", "warm"], "temperature_c": [0.0, 25.0], "humidity_pct": [60.0, 40.0]}


@pytest.fixture(scope="module")
def suite():
    from ecorust.emissions import load_suite

    return load_suite("neuralmoves")


def _score_or_error(suite, trajectories: Path, conditions: Path | None, columns) -> None:
    from ecorust.emissions.io import check_trajectories, read_conditions, score_trajectories
    from ecorust.tables import read_table

    try:
        frame = check_trajectories(read_table(trajectories, "trajectory table"), trajectories)
        table = read_conditions(conditions) if conditions is not None else None
        scored = score_trajectories(frame, suite, table, by=None)
    except EcorustError as error:
        _accept_error(error, conditions if conditions is not None and conditions.name in str(error) else trajectories,
                      columns)
        return
    co2 = scored["co2_g"].to_numpy()
    assert np.all(np.isfinite(co2)) and np.all(co2 >= 0)
    conditions_count = 1 if table is None else table.height
    assert scored.height == frame.height * conditions_count
    # Physical rows only: the check let nothing impossible through.
    assert frame["speed"].abs().max() <= 100.0


@FUZZ
@given(data=faulty_file(TRAJECTORIES))
def test_trajectories(tmp_path_factory, suite, data):
    path = tmp_path_factory.mktemp("trajectories") / "trajectories.csv"
    path.write_bytes(data)
    _score_or_error(suite, path, None, TRAJECTORIES)


@FUZZ
@given(data=faulty_file(CONDITIONS))
def test_conditions(tmp_path_factory, suite, data):
    folder = tmp_path_factory.mktemp("conditions")
    rows = [[str(TRAJECTORIES[name][index]) for name in TRAJECTORIES] for index in range(4)]
    (folder / "trajectories.csv").write_text(_csv(TRAJECTORIES, rows))
    (folder / "conditions.csv").write_bytes(data)
    _score_or_error(suite, folder / "trajectories.csv", folder / "conditions.csv", {**CONDITIONS, **TRAJECTORIES})


# --- IDM leader–follower pairs (calibration) -----------------------------------------------------

PAIRS = {
    "frame": list(range(6)),
    "vehicle_id": [1, 1, 1, 2, 2, 2],
    "leader_id": [2, 2, 2, -1, -1, -1],
    "position_m": [0.0, 5.0, 10.0, 20.0, 26.0, 32.0],
    "speed_mps": [10.0, 10.0, 10.0, 12.0, 12.0, 12.0],
    "length_m": [4.5] * 6,
    "time_s": [0.0, 0.5, 1.0, 0.0, 0.5, 1.0],
}


@FUZZ
@given(data=faulty_file(PAIRS))
def test_idm_pairs(tmp_path_factory, data):
    from ecorust.calibration import build_observations
    from ecorust.tables import read_table

    path = tmp_path_factory.mktemp("pairs") / "pairs.csv"
    path.write_bytes(data)
    try:
        observations = build_observations(read_table(path, "trajectory file"), min_observations=1)
    except EcorustError as error:
        _accept_error(error, path, PAIRS)
        return
    for data in observations.values():
        assert len(data) > 0
        for values in (data.gap_m, data.speed_mps, data.approach_rate_mps, data.next_speed_mps, data.step_s):
            assert np.all(np.isfinite(values))
        assert np.all(data.step_s > 0) and np.all(data.speed_mps >= 0)
