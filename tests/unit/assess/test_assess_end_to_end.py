"""`ecorust assess --profile smoke` end to end with real SUMO, and kill-and-resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

COMMAND = [sys.executable, "-m", "ecorust.cli", "assess", "--dataset", "sample-city", "--profile", "smoke", "--workers", "2"]
COMPARED_TABLES = ("selection", "decisions", "effectiveness", "adoption_curve", "inflow_margin", "spatial")


def assess(output: Path, *extra: str) -> subprocess.CompletedProcess:
    completed = subprocess.run([*COMMAND, "--output", str(output), *extra], capture_output=True, text=True, timeout=400)
    assert completed.returncode == 0, completed.stdout[-3000:] + completed.stderr[-3000:]
    return completed


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    output = tmp_path_factory.mktemp("smoke")
    assess(output)
    return output


def test_smoke_assessment_writes_tables_and_report(smoke_run: Path):
    summary = json.loads((smoke_run / "summary.json").read_text())
    assert summary["dataset"] == "sample-city" and summary["profile"] == "smoke"
    assert summary["intersections"] == 2
    assert summary["simulations_failed"] == 0
    assert [row["penetration"] for row in summary["adoption_curve"]] == [0.2, 1.0]
    selection = pl.read_parquet(smoke_run / "tables" / "selection.parquet")
    assert selection.height == summary["scenarios"] > 0
    assert selection["benefit"].min() >= 0  # never worse than the baseline
    assert (selection.filter(pl.col("chosen_controller") == "human")["benefit"] == 0).all()
    runs = pl.read_parquet(smoke_run / "tables" / "runs.parquet")
    assert runs["run_id"].is_unique().all() and runs.height == summary["simulations"]
    provenance = summary["provenance"]
    assert provenance["sumo_version"].startswith("Eclipse SUMO") and provenance["command_line"]
    assert [suite["name"] for suite in provenance["suites"]] == summary["suites"] == ["neuralmoves"]
    assert all(row["effectiveness_low"] <= row["effectiveness"] <= row["effectiveness_high"]
               for row in summary["adoption_curve"])
    geojson = json.loads((smoke_run / "intersections.geojson").read_text())
    assert len([f for f in geojson["features"] if f["geometry"]["type"] == "Point"]) == 2
    text = (smoke_run / "report.html").read_text()
    assert "data:image/png;base64," in text and "Emission reduction and throughput vs adoption" in text


def test_sigkill_mid_run_then_resume_gives_identical_results(smoke_run: Path, tmp_path: Path):
    output = tmp_path / "killed"
    process = subprocess.Popen(
        [*COMMAND, "--output", str(output), "--no-report"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    done = output / "shards" / "_done"
    deadline = time.monotonic() + 300
    try:
        while len(list(done.glob("*.json"))) < 2:
            assert process.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.1)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
    finished = len(list(done.glob("*.json")))
    assert not (output / "summary.json").exists()

    completed = assess(output, "--resume")
    summary = json.loads((output / "summary.json").read_text())
    assert summary["chunks_resumed"] >= finished
    assert summary["chunks_resumed"] < summary["chunks"]
    for name in COMPARED_TABLES:
        assert_frame_equal(
            pl.read_parquet(output / "tables" / f"{name}.parquet"),
            pl.read_parquet(smoke_run / "tables" / f"{name}.parquet"),
        )
    runs = pl.read_parquet(output / "tables" / "runs.parquet").drop("wall_s", "simulate_s", "score_s", "cpu_s")
    reference = pl.read_parquet(smoke_run / "tables" / "runs.parquet").drop("wall_s", "simulate_s", "score_s", "cpu_s")
    assert_frame_equal(runs, reference)  # no lost and no duplicated rows
    assert "resumed" in completed.stdout


def test_bad_dataset_rows_give_a_data_error_or_are_skipped(tmp_path: Path):
    table = pl.read_csv(Path(__file__).resolve().parents[3] / "data" / "sample-city" / "approaches.csv")
    bad = table.filter(pl.col("intersection_id").is_in([0, 3])).with_columns(
        aadt_per_lane=pl.col("aadt_per_lane").fill_null(5000.0),
        lane_length=pl.when((pl.col("intersection_id") == 3) & (pl.col("approach") == "B"))
        .then(-5.0)
        .otherwise(pl.col("lane_length")),
    )
    path = tmp_path / "approaches.csv"
    bad.write_csv(path)
    completed = subprocess.run([*COMMAND, "--dataset", str(path), "--output", str(tmp_path / "out")],
                               capture_output=True, text=True, timeout=300)
    assert completed.returncode == 2
    assert "DataError" in completed.stderr and "lane_length" in completed.stderr and "`3`" in completed.stderr
    skipped = assess(tmp_path / "skipped", "--dataset", str(path), "--skip-invalid", "--no-report")
    assert "skipped 1 intersection" in skipped.stderr
    summary = json.loads((tmp_path / "skipped" / "summary.json").read_text())
    assert summary["intersections"] == 1
