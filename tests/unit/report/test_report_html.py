"""Outcomes → selection → analyses → tables → offline HTML report, on synthetic run tables."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from ecorust.assess.outcomes import build_outcomes
from ecorust.assess.pipeline import evaluate, write_tables
from ecorust.exceptions import DataError
from ecorust.report import write_report

PENETRATIONS = (0.1, 0.2, 0.5, 1.0)
CONTROLLERS = ("human", "glosa", "policy:auto:pi1")


def synthetic_runs(rng: np.random.Generator, intersections: int = 6):
    """Runs and emissions as the simulation tasks would write them (made-up but plausible)."""
    runs, emissions = [], []
    for i in range(intersections):
        for hour in ("peak", "off_peak"):
            base_co2 = 150 + 20 * i + (30 if hour == "peak" else 0)
            for controller in CONTROLLERS:
                levels = (0.0,) if controller == "human" else PENETRATIONS
                for penetration in levels:
                    cut = 0.0 if controller == "human" else penetration * (0.1 + 0.02 * i) * (1.2 if "pi1" in controller else 1)
                    increases = (0.0,) if controller == "human" else (0.0, 25.0)
                    for increase in increases:
                        for replicate in range(2):
                            common = {"intersection_id": str(i), "hour": hour, "penetration": penetration,
                                      "controller": controller, "replicate": replicate, "inflow_increase_pct": increase}
                            runs.append({**common, "throughput_veh": 100.0 - (3 if (i == 5 and controller == "glosa") else 0),
                                         "queue_ratio_mean": 0.1 + increase / 100 + 0.01 * i, "queue_ratio_max": 0.9,
                                         "upstream_wait_s": 10.0 - 0.5 * (controller != "human") + rng.uniform(-0.05, 0.05),
                                         "ttc_s": 3.0 + rng.uniform(0, 1), "max_speed_mps": 14.0, "vehicles": 80.0})
                            if increase:
                                continue
                            for condition in ("c0", "c1"):
                                for powertrain in ("ice", "hybrid"):
                                    co2 = base_co2 * (1 - cut) * (1.1 if condition == "c1" else 1) * (0.7 if powertrain == "hybrid" else 1)
                                    emissions.append({**common, "condition": condition, "powertrain": powertrain,
                                                      "co2_g_per_vehicle": co2 * (1 + rng.normal(0, 0.002))})
    return pl.DataFrame(runs), pl.DataFrame(emissions)


def synthetic_scenarios(intersections: int = 6) -> pl.DataFrame:
    rows = []
    for i in range(intersections):
        for penetration in PENETRATIONS:
            for hour in ("peak", "off_peak"):
                for season, weather, condition in (("winter", "clear", "c0"), ("summer", "rain", "c1")):
                    for powertrain in ("ice", "hybrid"):
                        rows.append({"scenario_id": len(rows), "city": "testville", "intersection_id": str(i),
                                     "penetration": penetration, "hour": hour, "season": season, "weather": weather,
                                     "powertrain": powertrain, "condition": condition,
                                     "temperature_c": 0.0 if condition == "c0" else 25.0,
                                     "humidity_pct": 60.0 if condition == "c0" else 90.0,
                                     "inflow_per_lane_vph": 300.0 + 10 * i})
    return pl.DataFrame(rows)


@pytest.fixture(scope="module")
def assessment():
    runs, emissions = synthetic_runs(np.random.default_rng(3))
    features = pl.DataFrame({"intersection_id": [str(i) for i in range(6)], "speed_limit": [10.0 + i for i in range(6)],
                             "num_lane": [1.0, 2, 2, 3, 1, 2], "latitude": [40.0 + 0.01 * i for i in range(6)],
                             "longitude": [-111.9 + 0.01 * i for i in range(6)],
                             "aadt_veh": [8000.0 + 1000 * i for i in range(6)]})
    outcomes = build_outcomes(runs, emissions, synthetic_scenarios(), features)
    return evaluate(outcomes, replicates=500)


def test_outcomes_to_selection(assessment):
    chosen = assessment.tables["selection"]
    assert chosen.height == 6 * 4 * 2 * 2 * 2
    # Queue ratio at +25 %: 0.35 + 0.01 i > 0.3 everywhere, so r = 0.
    assert assessment.margin.increase_pct == 0.0
    # pi1 emits least (up to the noise at 10 %) and meets the constraints; nothing falls back.
    counts = dict(chosen["chosen_controller"].value_counts().iter_rows())
    assert "human" not in counts
    assert counts["policy:auto:pi1"] >= 0.9 * chosen.height
    curve = assessment.tables["adoption_curve"]
    assert curve["effectiveness"].is_sorted()
    assert 0.0 < curve["effectiveness"][0] < curve["effectiveness"][-1] < 0.5
    assert assessment.tables["venn"].height == 15
    assert assessment.summary["inflow_margin_pct"] == 0.0


def test_report_is_self_contained_html(assessment, tmp_path: Path):
    assessment.summary.update({"dataset": "testville", "profile": "test", "controllers": list(CONTROLLERS)})
    write_tables(assessment, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["adoption_curve"][0]["penetration"] == 0.1
    path = write_report(tmp_path)
    text = path.read_text()
    assert text.startswith("<!DOCTYPE html>")
    assert "http://" not in text and "https://" not in text and "<script" not in text  # offline
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', text)
    assert len(images) >= 8
    assert all(base64.b64decode(image)[:8] == b"\x89PNG\r\n\x1a\n" for image in images)
    for title in ("Emission reduction and throughput vs adoption", "Pareto curve", "Policy choice", "Safety",
                  "What drives the benefit", "Spatial map", "Peak vs off-peak", "By season and weather",
                  "Why candidates were rejected", "Read this first"):
        assert title in text
    assert (tmp_path / "figures" / "adoption_curve.png").is_file()


def test_report_headline_states_e_in_percent_and_tonnes_with_intervals(assessment, tmp_path: Path):
    assessment.summary.update({"dataset": "testville", "profile": "test", "controllers": list(CONTROLLERS),
                               "suite": "neuralmoves", "suites": ["neuralmoves"], "seeds": 2, "intersections": 6,
                               "dataset_origin": "synthetic", "horizon_s": 200})
    write_tables(assessment, tmp_path)
    text = write_report(tmp_path).read_text()
    headline = text[text.index('<div class="headline">'):text.index('<div class="caveats">')]
    full = next(row for row in assessment.summary["adoption_curve"] if row["penetration"] == 1.0)
    # "100% adoption: E = <b>x%</b> [low, high]; <b>t t CO2/year</b> [low, high] saved"
    expected = (f"100% adoption: E = <b>{100 * full['effectiveness']:.1f}%</b> "
                f"[{100 * full['effectiveness_low']:.1f}, {100 * full['effectiveness_high']:.1f}]")
    assert expected in headline
    assert f"<b>{full['co2_saved_t_per_year']:,.0f} t CO2/year</b>" in headline
    assert "annual average" in headline and "neuralmoves" in headline
    assert "synthetic" in text[text.index('<div class="caveats">'):]
    # Human column names and percentages, no raw fractions or `penetration` in the headline table.
    curve = text[text.index("Emission reduction and throughput vs adoption"):text.index("The same answer under")]
    assert "CO2 reduction E (95 % interval)" in curve and "penetration" not in curve.split("<table>")[1]
    assert "100%</td>" in curve


def test_report_of_a_corrupt_summary_or_table_is_a_data_error(assessment, tmp_path: Path):
    write_tables(assessment, tmp_path)
    (tmp_path / "tables" / "pareto.parquet").write_bytes(b"PAR1 truncated")
    with pytest.raises(DataError, match=r"pareto.parquet.*cannot be read"):
        write_report(tmp_path)
    (tmp_path / "summary.json").write_text('{"dataset": ')
    with pytest.raises(DataError, match="not valid JSON"):
        write_report(tmp_path)


def test_report_of_an_empty_folder_is_a_data_error(tmp_path: Path):
    with pytest.raises(DataError, match="summary.json"):
        write_report(tmp_path)


def test_geojson_has_a_point_per_intersection_with_its_benefit_per_level(assessment, tmp_path: Path):
    from ecorust.assess.pipeline import write_geojson

    approaches = pl.DataFrame({"intersection_id": [str(i) for i in range(6)], "num_lane": [2] * 6,
                               "aadt_per_lane": [1000.0 * (i + 1) for i in range(6)]})
    path = write_geojson(assessment, approaches, tmp_path)
    collection = json.loads(path.read_text())
    points = [f for f in collection["features"] if f["geometry"]["type"] == "Point"]
    assert len(points) == 6
    spatial = assessment.tables["spatial"]
    first = next(f for f in points if f["properties"]["intersection_id"] == "2")
    expected = spatial.filter((pl.col("intersection_id") == "2") & (pl.col("penetration") == 1.0))["benefit"][0]
    assert first["properties"]["benefit_100pct"] == pytest.approx(expected)
    assert {"benefit_10pct", "benefit_20pct", "benefit_50pct"} <= set(first["properties"])
    assert first["properties"]["aadt_veh"] == pytest.approx(6000.0)
    assert first["geometry"]["coordinates"] == pytest.approx([-111.9 + 0.02, 40.02])


def test_approach_lines_of_the_embedded_salt_lake_city_follow_its_networks():
    # The embedded IntersectionZoo networks are schematic legs in local metres: each approach
    # edge `<leg>2TL` becomes a line (lon, lat) ending at the junction, placed at the
    # intersection's published coordinates, as long as the network's lane (by hand: haversine).
    import math

    from ecorust.assess.pipeline import _approach_geometry, load_stage

    loaded = load_stage("salt-lake-city", False, [])
    lines = _approach_geometry(loaded, ["0"])["0"]
    assert sorted(lines) == ["A", "B", "C", "D"]
    row = loaded.approaches.filter(pl.col("intersection_id").cast(pl.String) == "0").row(0, named=True)
    lat0, lon0 = row["latitude"], row["longitude"]

    def metres(a, b):
        p1, p2 = math.radians(a[1]), math.radians(b[1])
        h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(math.radians(b[0] - a[0]) / 2) ** 2
        return 2 * 6_371_008.8 * math.asin(math.sqrt(h))

    # net.net.xml of intersection 0: lane A2TL_0 runs 434 m from (472.17, 1398.22) to (472.17,
    # 964.35) towards the junction at (476.97, 953.95), i.e. from the north.
    a = lines["A"]
    assert metres(a[0], a[-1]) == pytest.approx(1398.22 - 964.35, rel=1e-3)
    assert metres(a[-1], [lon0, lat0]) == pytest.approx(math.hypot(476.97 - 472.17, 964.35 - 953.95), rel=1e-2)
    assert a[0][1] > lat0 > lines["C"][0][1]  # A comes from the north, C from the south
    assert _approach_geometry(load_stage("sample-city", False, []), ["0"]) == {}
