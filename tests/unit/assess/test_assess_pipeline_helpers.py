"""Pieces of the assessment pipeline that need no SUMO: profiles, sampling, seeds, powertrains, AADT."""

from __future__ import annotations

from dataclasses import replace

import polars as pl
import pytest

from ecorust.assess import pipeline
from ecorust.assess.pipeline import PROFILES, assess_impact
from ecorust.assess.profiles import (
    Profile,
    Run,
    pick_intersections,
    pick_within_budget,
    plan_runs,
    run_cost_s,
    safety_sample,
)
from ecorust.assess.tasks import _powertrain_variant
from ecorust.datasets import load_dataset
from ecorust.exceptions import ConfigError


def test_profiles_start_their_inflow_grid_at_zero_and_full_is_the_study():
    for profile in PROFILES.values():
        assert profile.inflow_increases_pct[0] == 0.0
    full = PROFILES["full"]
    assert (full.seeds, full.horizon_steps, full.warmup_steps, full.max_intersections) == (5, 1500, 50, None)
    assert full.penetrations == (0.1, 0.2, 0.5, 1.0)


@pytest.mark.parametrize(
    ("options", "message"),
    [({"profile": "huge"}, "unknown profile"), ({"seeds": 0}, "seeds must be"), ({"max_intersections": 0}, "max_intersections")],
)
def test_bad_options_raise_config_error(tmp_path, options, message):
    with pytest.raises(ConfigError, match=message):
        assess_impact(output=tmp_path, **options)


def test_intersections_are_spread_evenly_and_deterministically():
    ids = list(range(24))
    assert pick_intersections(ids, 2) == [0, 23]
    assert pick_intersections(ids, 4) == [0, 8, 15, 23]
    assert pick_intersections(ids, None) == ids
    assert pick_intersections(ids, 100) == ids


def test_seeds_are_shared_by_controllers_and_differ_by_intersection_and_hour():
    seed = pipeline._seed(0, "c", "1", "peak")
    assert seed == pipeline._seed(0, "c", "1", "peak")
    assert len({seed, pipeline._seed(0, "c", "2", "peak"), pipeline._seed(0, "c", "1", "off_peak"),
                pipeline._seed(1, "c", "1", "peak")}) == 4
    assert 0 <= seed < 2**30


def test_powertrain_variant_reassigns_fuels_per_vehicle_with_the_given_shares():
    vehicles = [f"v{i}" for i in range(2000)]
    trajectories = pl.DataFrame({"vehicle_id": vehicles * 2, "fuel": ["gas", "diesel"] * 2000})
    same = _powertrain_variant(trajectories, 0.0, 0.0)
    assert same.equals(trajectories)
    variant = _powertrain_variant(trajectories, 0.3, 0.2)
    per_vehicle = variant.group_by("vehicle_id").agg(pl.col("fuel").n_unique().alias("fuels"), pl.col("fuel").first())
    assert (per_vehicle["fuels"] == 1).all()  # every step of a vehicle has the same fuel
    shares = per_vehicle["fuel"].value_counts(normalize=True)
    share = dict(zip(shares["fuel"], shares["proportion"], strict=True))
    assert share["electric"] == pytest.approx(0.3, abs=0.04)
    assert share["hybrid"] == pytest.approx(0.2, abs=0.04)
    assert variant.equals(_powertrain_variant(trajectories, 0.3, 0.2))
    assert set(_powertrain_variant(trajectories, 1.0, 0.0)["fuel"]) == {"electric"}


def test_sample_city_aadt_is_imputed_on_its_road_graph():
    dataset = load_dataset("sample-city")
    incoming = dataset.approaches.filter(pl.col("num_lane") > 0)
    assert incoming["aadt_per_lane"].null_count() > 0  # a partial count set
    notes: list[str] = []
    filled = pipeline.impute_aadt(dataset, False, notes).filter(pl.col("num_lane") > 0)
    assert filled["aadt_per_lane"].null_count() == 0
    assert (filled["aadt_per_lane"] >= 0).all()
    observed = filled.filter(~pl.col("imputed_aadt"))
    assert observed["aadt_per_lane"].equals(incoming.filter(pl.col("aadt_per_lane").is_not_null())["aadt_per_lane"])
    assert "flow decomposition" in notes[0]


def test_missing_aadt_without_road_graph_is_a_data_error_naming_rows(tmp_path):
    table = load_dataset("sample-city").approaches.drop("edge_id")
    path = tmp_path / "approaches.csv"
    table.write_csv(path)
    from ecorust.exceptions import DataError

    with pytest.raises(DataError, match=r"aadt_per_lane.*intersection `0` approach"):
        pipeline.impute_aadt(load_dataset(path), False, [])
    with pytest.warns(Warning, match="skipping"):
        kept = pipeline.impute_aadt(load_dataset(path), True, [])
    assert kept["aadt_per_lane"].filter(kept["num_lane"] > 0).null_count() == 0


def test_quick_profile_plans_every_level_and_seed_and_a_budget_limits_intersections():
    quick = PROFILES["quick"]
    runs = plan_runs(quick, ["glosa"], lambda controller, penetration: True, stress=False)
    # Per hour: 3 baseline seeds + 4 adoption levels × 3 seeds; stress runs come later (gated).
    assert len(runs) == 2 * (3 + 4 * 3)
    assert sum(run.safety for run in runs) == 1 + 4  # safety on the first seed, peak hour only
    assert len(plan_runs(quick, ["glosa"], lambda c, p: True, safety=False, stress=True)) == 2 * (3 + 4 * (3 + 1))
    with_stress = plan_runs(quick, ["glosa"], lambda c, p: True)
    assert all(not run.safety and not run.score for run in with_stress if run.inflow_increase_pct > 0)
    budget = replace(quick, cpu_budget_s=1000.0, max_intersections=6, min_intersections=3)
    ids = list(range(24))
    assert pick_within_budget(ids, budget, dict.fromkeys(ids, 100.0)) == pick_intersections(ids, 6)
    assert len(pick_within_budget(ids, budget, dict.fromkeys(ids, 1000.0 / 4.5))) == 4
    assert len(pick_within_budget(ids, budget, dict.fromkeys(ids, 1e9))) == budget.min_intersections
    assert pick_within_budget(ids, quick, dict.fromkeys(ids, 1e9)) == ids  # the quick profile covers the city


def test_profiles_and_runs_are_keyword_only():
    with pytest.raises(TypeError):
        Profile("x", 1, (1.0,), ("peak",), 1, 50, 100, (0.0,))  # type: ignore[misc]
    run = Run(hour="peak", controller="glosa", penetration=0.2, inflow_increase_pct=0.0, replicate=1, score=True, safety=False)
    assert run.run_id("7") == "7/peak/p0.2/glosa/s1/r0"
    assert run_cost_s(PROFILES["quick"], run) > 0


def test_safety_sample_spreads_a_share_of_the_intersections():
    ids = [str(i) for i in range(24)]
    sample = safety_sample(ids, 1 / 3)
    assert len(sample) == 8 and {"0", "23"} <= sample
    assert safety_sample(ids, 1.0) == set(ids) and safety_sample(ids, 0.0) == set()


def _selected_policy_data(root, residual_on):
    """A policy folder with one selected partition (only the metadata: candidates and costs read no weights)."""
    import json

    folder = root / "adoption100-lanes1-phases1" / "pi1"
    folder.mkdir(parents=True)
    (folder / "policy.json").write_text(json.dumps({"action": {"residual_on": residual_on}}))
    (root / "selection.json").write_text(json.dumps({"pi1": ["adoption100-lanes1-phases1"], "pi2": []}))
    return folder


def test_learned_candidates_come_only_with_plan_since_policy_auto_drives_through_it(tmp_path, monkeypatch):
    import ecorust.rl.controller as controller

    _selected_policy_data(tmp_path, "plan")
    monkeypatch.setattr(controller, "POLICY_DATA", tmp_path)
    notes: list[str] = []
    assert pipeline._default_candidates(notes, ("pi1",), plan=True) == ["policy:auto:pi1", "plan", "glosa"]
    assert pipeline._default_candidates(notes, ("pi1",), plan=False) == ["glosa"]
    assert any("`policy:auto:pi1` not a default candidate" in note for note in notes)


def test_runs_through_the_planner_are_priced_as_plan_runs(tmp_path):
    from ecorust.assess.profiles import drives_with_plan

    on_plan = _selected_policy_data(tmp_path / "a", "plan")
    on_rule = _selected_policy_data(tmp_path / "b", "anticipate")
    assert drives_with_plan("plan") and drives_with_plan("plan:replan=1") and drives_with_plan("policy:auto:pi2")
    assert drives_with_plan(f"policy:{on_plan}") and drives_with_plan(f"policy:{on_plan / 'policy.safetensors'}")
    assert not drives_with_plan(f"policy:{on_rule}") and not drives_with_plan("glosa")
    assert not drives_with_plan(f"policy:{tmp_path / 'missing'}")
    quick = PROFILES["quick"]
    run = Run(hour="peak", controller="glosa", penetration=1.0, inflow_increase_pct=0.0, replicate=0, score=True, safety=False)
    cost = {c: run_cost_s(quick, replace(run, controller=c), 20_000.0) for c in ("glosa", "plan", f"policy:{on_rule}", f"policy:{on_plan}")}
    # A residual policy on plan costs a plan run plus the network; on a rule, a model run plus the network.
    assert cost[f"policy:{on_plan}"] - cost["plan"] == pytest.approx(cost[f"policy:{on_rule}"] - cost["glosa"])
    assert cost["plan"] > cost[f"policy:{on_rule}"] > cost["glosa"]
