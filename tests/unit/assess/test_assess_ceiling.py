"""The signal-free ceiling inside the assessment (`ecorust assess --ceiling`)."""

from __future__ import annotations

import polars as pl
import pytest

from ecorust.assess.ceiling import ceiling_tables
from ecorust.assess.effectiveness import DEFAULT_HOUR_WEIGHTS


def _headline() -> pl.DataFrame:
    rows = []
    for intersection in ("1", "2"):
        for level in (0.2, 1.0):
            rows.append({"scenario_id": f"{intersection}/peak/{level}", "city": "c", "intersection_id": intersection,
                         "hour": "peak", "penetration": level, "condition": "spring", "powertrain": "ice"})
    return pl.DataFrame(rows)


def _seed_co2(base: dict[str, list[float]]) -> pl.DataFrame:
    rows = []
    for intersection, values in base.items():
        for level in (0.2, 1.0):
            for replicate, value in enumerate(values):
                rows.append({"scenario_id": f"{intersection}/peak/{level}", "controller": "human", "suite": "s",
                             "replicate": replicate, "co2_g_per_vehicle": value})
    return pl.DataFrame(rows)


def _held(groups: dict[str, list[list[tuple[float, int]]]]) -> pl.DataFrame:
    """Per intersection, per replicate: (g per vehicle, complete vehicles) of each held group."""
    rows = []
    for intersection, replicates in groups.items():
        for replicate, parts in enumerate(replicates):
            for index, (grams, vehicles) in enumerate(parts):
                rows.append({"intersection_id": intersection, "hour": "peak", "condition": "spring", "powertrain": "ice",
                             "suite": "s", "replicate": replicate, "held_group": f"g{index}",
                             "co2_g_per_vehicle": grams, "vehicles_complete": vehicles})
    return pl.DataFrame(rows)


def test_ceiling_pools_the_groups_by_vehicles_and_compares_with_the_baseline():
    # Intersection 1: groups of 10 vehicles at 70 g and 30 at 90 g pool to 85 g (not the group
    # mean 80), against 100 g with the signal: 15 %. Intersection 2: 170 g against 200 g: 15 %.
    # Every seed saves the same share, so the bootstrap interval is the point.
    held = _held({"1": [[(70.0, 10), (90.0, 30)], [(70.0, 10), (90.0, 30)]],
                  "2": [[(150.0, 20), (190.0, 20)], [(150.0, 20), (190.0, 20)]]})
    base = _seed_co2({"1": [100.0, 100.0], "2": [200.0, 200.0]})
    effectiveness = pl.DataFrame({"suite": ["s", "s"], "penetration": [0.2, 1.0], "effectiveness": [0.01, 0.03]})
    city, per_intersection = ceiling_tables(_headline(), base, held, ["s"], hour_weights=DEFAULT_HOUR_WEIGHTS,
                                            effectiveness=effectiveness, replicates=200)
    row = city.row(0, named=True)
    assert row["suite"] == "s" and row["default"] is True
    assert row["ceiling"] == pytest.approx(0.15)
    assert row["ceiling_low"] == pytest.approx(0.15) and row["ceiling_high"] == pytest.approx(0.15)
    assert row["signal_g_per_vehicle"] == pytest.approx(150.0) and row["free_g_per_vehicle"] == pytest.approx(127.5)
    assert row["captured"] == pytest.approx(0.03 / 0.15) and row["captured_at"] == 1.0
    assert row["intersections"] == 2 and row["seeds"] == 2
    assert per_intersection["intersection_id"].to_list() == ["1", "2"]
    assert per_intersection["ceiling"].to_list() == pytest.approx([0.15, 0.15])


def test_ceiling_interval_comes_from_the_seeds_and_intersections():
    # Different shares per intersection and seed: the interval must contain the point and have width.
    held = _held({"1": [[(80.0, 10)], [(95.0, 10)]], "2": [[(160.0, 10)], [(150.0, 10)]]})
    base = _seed_co2({"1": [100.0, 100.0], "2": [200.0, 200.0]})
    city, _ = ceiling_tables(_headline(), base, held, ["s"], hour_weights=DEFAULT_HOUR_WEIGHTS, replicates=500)
    row = city.row(0, named=True)
    # Seed means: free 87.5 and 155 against 100 and 200 → 1 − 242.5 / 300.
    assert row["ceiling"] == pytest.approx(1 - 242.5 / 300)
    assert row["ceiling_low"] < row["ceiling"] < row["ceiling_high"]
    assert "captured" not in city.columns


def test_no_held_runs_give_empty_tables():
    city, per_intersection = ceiling_tables(_headline(), _seed_co2({"1": [1.0], "2": [1.0]}), pl.DataFrame(), ["s"],
                                            hour_weights=DEFAULT_HOUR_WEIGHTS)
    assert city.is_empty() and per_intersection.is_empty()


@pytest.fixture(scope="module")
def ceiling_run(tmp_path_factory):
    """The smoke profile on two real Salt Lake City intersections, with the ceiling."""
    from ecorust.assess.pipeline import assess_impact

    output = tmp_path_factory.mktemp("ceiling")
    assessment = assess_impact("salt-lake-city", output=output, profile="smoke", workers=2, ceiling=True, report=True)
    return output, assessment


def test_assess_ceiling_runs_share_the_baseline_demand_and_cover_every_leg(ceiling_run):
    from ecorust.executor import read_table

    output, assessment = ceiling_run
    runs = assessment.tables["runs"]
    held = read_table(output / "ceiling", "runs")
    baseline = runs.filter((pl.col("controller") == "human") & (pl.col("inflow_increase_pct") == 0))
    assert held.height == assessment.summary["ceiling_simulations"] > 0
    assert held["held_group"].null_count() == 0
    # Same seed as the baseline run of its (intersection, hour, replicate): the same demand.
    joined = held.join(baseline.select("intersection_id", "hour", "replicate", "seed", demanded="vehicles_demanded"),
                       on=["intersection_id", "hour", "replicate"], how="left")
    assert (joined["seed"] == joined["seed_right"]).all()
    assert (joined["vehicles_demanded"] == joined["demanded"]).all()
    # Every leg is held green in exactly one run per baseline run.
    for (intersection,), part in held.group_by("intersection_id"):
        legs = [leg for group in part.filter(pl.col("replicate") == 0)["held_group"].unique().to_list() for leg in group.split()]
        assert len(legs) == len(set(legs)) >= 2


def test_assess_ceiling_is_positive_and_matches_the_raw_runs(ceiling_run):
    from ecorust.executor import read_table

    output, assessment = ceiling_run
    city = assessment.tables["ceiling"]
    assert city.height == len(assessment.summary["suites"])
    for row in city.iter_rows(named=True):
        # The signal costs CO2: with every group held green the vehicles emit less.
        assert row["free_g_per_vehicle"] < row["signal_g_per_vehicle"]
        assert 0 < row["ceiling_low"] <= row["ceiling"] <= row["ceiling_high"] < 1
    # One hour, one seed: an intersection's ceiling is 1 − Σ free / Σ signal over the seasons, from
    # the raw shards (pooled per vehicle over the groups), independently of ceiling_tables.
    suite = assessment.summary["suite"]
    held = read_table(output / "ceiling", "emissions").filter(pl.col("suite") == suite)
    base = read_table(output, "emissions").filter(
        (pl.col("suite") == suite) & (pl.col("controller") == "human") & (pl.col("powertrain") == "ice")
        & pl.col("condition").is_in(held["condition"].unique().implode())
    )
    per_intersection = assessment.tables["ceiling_by_intersection"]
    for intersection in per_intersection["intersection_id"].to_list():
        mine = held.filter(pl.col("intersection_id") == intersection)
        free = mine.group_by("condition").agg(
            g=(pl.col("co2_g_per_vehicle") * pl.col("vehicles_complete")).sum() / pl.col("vehicles_complete").sum())
        signal = base.filter(pl.col("intersection_id") == intersection).select("condition", s="co2_g_per_vehicle")
        both = free.join(signal, on="condition")
        expected = 1 - both["g"].sum() / both["s"].sum()
        got = per_intersection.filter(pl.col("intersection_id") == intersection)["ceiling"].item()
        assert got == pytest.approx(expected, rel=1e-9)
    spatial = assessment.tables["spatial"]
    assert "ceiling" in spatial.columns and spatial["ceiling"].null_count() == 0
    text = (output / "report.html").read_text()
    assert "signal-free ceiling" in text
