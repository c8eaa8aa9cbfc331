"""Frames as they arrive: chunked columns, categorical fuels, Arrow layouts, small per-step calls.

``Suite.score`` reads the columns' Arrow chunks in place (no join) and resolves vehicles in Rust
from the fuel strings' buffers; these tests check that the results and the error messages do not
depend on how a frame is laid out in memory.
"""

from __future__ import annotations

import numpy as np
import polars as pl
import pyarrow as pa
import pytest
from ecorust.emissions import load_suite
from ecorust.emissions.demo import synthetic_trajectories
from ecorust.emissions.suite import _text_chunks
from ecorust.exceptions import DataError

CONDITIONS = pl.DataFrame({"condition": ["cold", "warm"], "temperature_c": [-3.0, 28.0], "humidity_pct": [60.0, 40.0]})


@pytest.fixture(scope="module")
def suite():
    return load_suite("neuralmoves")


@pytest.fixture(scope="module")
def chunked():
    """A frame whose columns are cut at different rows (speed and fuel re-sliced differently)."""
    parts = [synthetic_trajectories(vehicles=120, seed=seed) for seed in (3, 4, 5)]
    frame = pl.concat(parts)
    # Re-cut two columns at other boundaries: segments must cross every column's chunk ends.
    speed = pl.concat([frame["speed"].slice(0, 7_001), frame["speed"].slice(7_001)])
    fuel = pl.concat([frame["fuel"].slice(0, 12_345), frame["fuel"].slice(12_345, 5), frame["fuel"].slice(12_350)])
    frame = frame.with_columns(speed=speed, fuel=fuel)
    assert frame["speed"].n_chunks() > 1 and frame["fuel"].n_chunks() > 1
    assert frame.height > 16_384 * 2  # more than one engine chunk: the parallel path
    return frame


@pytest.mark.parametrize("mode", ["exact", "lut"])
def test_chunked_frames_score_as_contiguous_ones(suite, chunked, mode):
    flat = chunked.rechunk()
    assert flat["speed"].n_chunks() == 1
    for threads in (1, 2):
        one = suite.score(chunked, CONDITIONS, mode=mode, threads=threads)
        two = suite.score(flat, CONDITIONS, mode=mode, threads=threads)
        assert one.equals(two)
    grouped = suite.score(chunked, CONDITIONS, mode=mode, by="vehicle_id")
    grouped_flat = suite.score(flat, CONDITIONS, mode=mode, by="vehicle_id")
    assert grouped["vehicle_id"].equals(grouped_flat["vehicle_id"])
    np.testing.assert_allclose(grouped["co2_g"].to_numpy(), grouped_flat["co2_g"].to_numpy(), rtol=1e-12)


def test_fuel_as_categorical_enum_or_sliced_strings(suite, chunked):
    expected = suite.score(chunked)["co2_g"]
    for dtype in (pl.Categorical, pl.Enum(["gas", "diesel", "hybrid", "electric"])):
        assert suite.score(chunked.with_columns(pl.col("fuel").cast(dtype)))["co2_g"].equals(expected)
    # A slice: Arrow views with an offset into the buffers.
    part = chunked.slice(1_000, 20_000)
    assert suite.score(part)["co2_g"].equals(expected.slice(1_000, 20_000))


def test_resolution_reads_views_and_offsets_alike(suite, chunked):
    fuel = chunked["fuel"]
    classes = [chunked["vehicle_class"].to_numpy()]
    years = [chunked["model_year"].to_numpy()]
    views = _text_chunks(fuel)
    assert views is not None and views[0][0] is not None  # string_view layout
    arrow = pa.array(fuel.to_list(), type=pa.large_string())
    buffers = arrow.buffers()
    offsets = [(None, np.frombuffer(buffers[1], np.int64).copy(), [np.frombuffer(buffers[2], np.uint8)])]
    from_views, problem = suite._model_table.resolve(classes, years, views)
    from_offsets, problem_offsets = suite._model_table.resolve(classes, years, offsets)
    assert problem is None and problem_offsets is None
    np.testing.assert_array_equal(from_views, from_offsets)
    np.testing.assert_array_equal(from_views, suite.model_index(chunked["vehicle_class"], fuel, chunked["model_year"]))


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("speed", float("nan"), "column `speed` is `NaN` at row 20000"),
        ("fuel", "hydrogen", "column `fuel` is `hydrogen` at row 20000"),
        ("model_year", 1990, "model_year `1990` \\(column `model_year`, row 20000\\)"),
        # A long (not inlined) unknown fuel string.
        ("fuel", "compressed natural gas", "column `fuel` is `compressed natural gas` at row 20000"),
    ],
)
def test_errors_in_later_chunks_name_the_row_of_the_frame(suite, chunked, column, value, message):
    values = chunked[column].to_list()
    values[20_000] = value
    broken = chunked.with_columns(pl.Series(column, values, dtype=chunked[column].dtype))
    broken = pl.concat([broken.slice(0, 9_999), broken.slice(9_999)])  # two chunks per column
    for mode in ("exact", "lut"):
        with pytest.raises(DataError, match=message):
            suite.score(broken, mode=mode)


def test_fuel_error_wins_over_an_earlier_missing_model(suite, chunked):
    # The Python path checks every fuel before the models: the engine reports the same.
    years = chunked["model_year"].to_list()
    years[5] = 1990
    fuels = chunked["fuel"].to_list()
    fuels[30_000] = "steam"
    broken = chunked.with_columns(pl.Series("model_year", years), pl.Series("fuel", fuels))
    with pytest.raises(DataError, match="column `fuel` is `steam` at row 30000"):
        suite.score(broken)


def test_small_model_index_calls_equal_the_array_path(suite):
    classes, fuels, years = zip(*suite._known)
    everything = suite.model_index(np.array(classes), pl.Series(fuels), np.array(years))
    one_by_one = [int(suite.model_index([c], [f], [y])[0]) for c, f, y in zip(classes, fuels, years)]
    assert everything.tolist() == one_by_one
    # Unknown types still go through the array path: its results and errors.
    assert suite.model_index([77], ["electric"], [1950]).tolist() == [-1]
    with pytest.raises(DataError, match="no model for vehicle_class `21`, fuel `gas`, model_year `1990`"):
        suite.model_index([21], ["gas"], [1990])
    with pytest.raises(DataError, match="column `fuel` is `coal`"):
        suite.model_index([21, 21], ["gas", "coal"], [2015, 2015])


def test_per_step_rates_accept_any_array_like_and_repeat_exactly(suite):
    index = suite.model_index([21, 31, 42, 21], ["gas", "diesel", "diesel", "electric"], [2015, 2012, 2019, 2019])
    speed, accel, grade = [3.0, 10.0, 7.5, 4.0], [0.5, -1.0, 0.0, 1.0], [0.0, 2.0, -1.0, 0.0]
    for mode in ("exact", "lut"):
        arrays = suite.rate_g_per_s(np.array(speed), np.array(accel), np.array(grade), index, 12.0, 70.0, mode=mode)
        lists = suite.rate_g_per_s(speed, accel, grade, index.tolist(), 12.0, 70.0, mode=mode)
        scalar_grade = suite.rate_g_per_s(np.array(speed), np.array(accel), 0.0, index, 12.0, 70.0, mode=mode)
        np.testing.assert_array_equal(arrays, lists)
        assert arrays[3] == 0.0
        # Same rows, other condition, then back: the cached condition does not leak.
        other = suite.rate_g_per_s(np.array(speed), np.array(accel), np.array(grade), index, 30.0, 20.0, mode=mode)
        assert not np.array_equal(other, arrays)
        again = suite.rate_g_per_s(np.array(speed), np.array(accel), np.array(grade), index, 12.0, 70.0, mode=mode)
        np.testing.assert_array_equal(again, arrays)
        assert scalar_grade[0] == arrays[0]
        # One row alone (the one-sample kernel) gives the bits of the row in a batch.
        for row in range(4):
            alone = suite.rate_g_per_s(speed[row : row + 1], accel[row : row + 1], grade[row : row + 1],
                                       index[row : row + 1], 12.0, 70.0, mode=mode)
            assert alone[0] == arrays[row]
