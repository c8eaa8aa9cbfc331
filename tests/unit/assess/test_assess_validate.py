"""Every option that can be checked before the first simulation fails before it, naming the option."""

from __future__ import annotations

import time

import polars as pl
import pytest

from ecorust.assess.pipeline import OUTPUT_MARKER, assess_impact, validate_options
from ecorust.datasets import load_dataset
from ecorust.exceptions import ConfigError, DataError


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"controllers": ["nosuch"]}, r"--controller `nosuch`.*unknown controller"),
        ({"controllers": ["glosa", "policy:/no/such/policy"]}, r"--controller `policy:/no/such/policy`"),
        ({"suite": "nosuch"}, r"--suite `nosuch` cannot be loaded"),
        ({"suite": ["neuralmoves", "nosuch"]}, r"--suite `nosuch`"),
        ({"workers": 0}, r"--workers must be ≥ 1"),
        ({"workers": -3}, r"--workers must be ≥ 1"),
        ({"executor": "spark"}, r"unknown executor `spark`"),
        ({"address": "127.0.0.1:6379"}, r"--address is only used with --executor ray"),
        ({"profile": "huge"}, r"unknown profile"),
        ({"seeds": 0}, r"seeds must be"),
        ({"max_intersections": 0}, r"max_intersections"),
        ({"queue_statistic": "median"}, r"--queue-statistic"),
        ({"constraint_rule": "lenient"}, r"--constraint-test"),
        ({"adoption": [0.0]}, r"--adoption levels must be in \(0, 1\]"),
        ({"adoption": [1.5]}, r"--adoption levels must be in \(0, 1\]"),
        ({"adoption": []}, r"--adoption levels"),
    ],
)
def test_bad_options_fail_in_seconds_before_any_simulation(tmp_path, options, message):
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=message):
        assess_impact(output=tmp_path / "out", **options)
    assert time.perf_counter() - started < 60  # no simulation ran (one takes longer under load)
    assert not (tmp_path / "out" / "shards").exists()


def test_output_folder_of_someone_else_is_refused_unless_overwrite(tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("do not delete")
    with pytest.raises(ConfigError, match=r"not empty and was not written by ecorust"):
        validate_options(output=foreign)
    validate_options(output=foreign, overwrite=True)
    assert (foreign / "thesis.tex").read_text() == "do not delete"
    assert (foreign / OUTPUT_MARKER).is_file()
    validate_options(output=foreign)  # marked now: accepted without --overwrite


def test_output_that_is_a_file_or_unwritable_is_refused(tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(ConfigError, match="not a folder"):
        validate_options(output=path)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        import os

        if os.access(locked, os.W_OK):  # running as root: permissions do not bind
            pytest.skip("permissions do not restrict this user")
        with pytest.raises(ConfigError, match="not writable"):
            validate_options(output=locked / "out")
    finally:
        locked.chmod(0o700)


def test_a_stale_report_is_removed_when_a_new_run_starts(tmp_path):
    output = tmp_path / "out"
    validate_options(output=output)
    (output / "report.html").write_text("<html>old</html>")
    (output / "summary.json").write_text("{}")
    validate_options(output=output)
    assert not (output / "report.html").exists() and not (output / "summary.json").exists()


def test_road_graph_that_does_not_match_the_approaches_names_the_edges(tmp_path):
    dataset = load_dataset("sample-city")
    folder = tmp_path / "city"
    folder.mkdir()
    approaches = dataset.approaches.with_columns(
        edge_id=pl.when(pl.col("aadt_per_lane").is_null() & (pl.col("num_lane") > 0))
        .then(pl.lit("nowhere-7"))
        .otherwise(pl.col("edge_id").cast(pl.String))
    )
    approaches.write_csv(folder / "approaches.csv")
    source = dataset.info
    (folder / "road_graph.csv").write_bytes(source.road_graph.read_bytes())
    (folder / "aadt_counts.csv").write_bytes(source.counts.read_bytes())
    (folder / "dataset.toml").write_text((source.road_graph.parent / "dataset.toml").read_text())
    with pytest.raises(DataError, match=r"road graph `road_graph.csv` does not have: intersection `0` approach `A` \(edge_id `nowhere-7`\)"):
        assess_impact(folder / "approaches.csv", output=tmp_path / "out")


def test_adoption_and_ceiling_override_the_profile(tmp_path):
    options = validate_options(profile="full", adoption=[1.0, 0.2, 1.0], ceiling=False, output=tmp_path / "out")
    assert options.profile.penetrations == (0.2, 1.0) and options.profile.ceiling is False
    assert validate_options(profile="quick", output=tmp_path / "out").profile.ceiling is False
    assert validate_options(profile="full", output=tmp_path / "out").profile.ceiling is True


def test_cli_adoption_reads_fractions_and_percentages():
    from ecorust.commands.assess import _levels

    assert _levels("10,100") == [0.1, 1.0] and _levels("0.2") == [0.2] and _levels(None) is None
    with pytest.raises(ConfigError, match="--adoption must be comma-separated numbers"):
        _levels("ten")
