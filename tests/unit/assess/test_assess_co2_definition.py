"""One definition of CO2 per vehicle: `simulate`, `rl.evaluate` and `assess` agree on the same run."""

from __future__ import annotations

import polars as pl
import pytest

from ecorust import sumo
from ecorust.assess.pipeline import impute_aadt
from ecorust.assess.tasks import SimulationTask, _scenario_of, run_simulation_task
from ecorust.datasets import load_dataset
from ecorust.emissions import load_suite
from ecorust.sumo.metrics import co2_per_vehicle, complete_vehicle_ids, run_co2_per_vehicle


@pytest.fixture(scope="module")
def task() -> SimulationTask:
    approaches = impute_aadt(load_dataset("sample-city"), False, []).with_columns(pl.col("intersection_id").cast(pl.String))
    rows = approaches.filter(pl.col("intersection_id") == "3").drop("city")
    return SimulationTask(
        run_id="3/peak/p1/glosa/s0/r0", city="sample", intersection_id="3", hour="peak", penetration=1.0,
        controller="glosa", replicate=0, seed=11, inflow_increase_pct=0.0,
        approaches=tuple(tuple(sorted(row.items())) for row in rows.to_dicts()), intersection_dir=None,
        warmup_steps=50, horizon_steps=240, score=True, conditions=(("default", 20.0, 50.0),),
        powertrains=(("ice", 0.0, 0.0),), suites=("neuralmoves",), scoring_mode="exact", safety=False,
    )


def test_simulate_evaluate_and_assess_report_the_same_co2_per_vehicle(task):
    # `ecorust simulate` and rl.evaluate: sumo.run's scored result (evaluate reads it through
    # run_co2_per_vehicle); assess: the worker task (cached network, scoring under its suites).
    result = sumo.run(_scenario_of(task), task.controller, task.seed, safety=False)
    simulate_value = float(result.metrics_frame()["co2_g_per_vehicle__default"][0])
    evaluate_value = run_co2_per_vehicle(result)
    assess_row = run_simulation_task(task)["emissions"].row(0, named=True)
    assert simulate_value == pytest.approx(evaluate_value, rel=1e-12)
    assert assess_row["co2_g_per_vehicle"] == pytest.approx(simulate_value, rel=1e-9)
    # The definition: per complete traversal, not per vehicle seen.
    complete = complete_vehicle_ids(result)
    assert 0 < assess_row["vehicles_complete"] == complete.len() < assess_row["vehicles_seen"]
    conditions = pl.DataFrame({"condition": ["default"], "temperature_c": [20.0], "humidity_pct": [50.0]})
    by_hand = load_suite("neuralmoves").score(result.trajectories, conditions, by=["vehicle_id"]).filter(
        pl.col("vehicle_id").is_in(complete.implode())
    )["co2_g"].mean()
    assert by_hand == pytest.approx(simulate_value, rel=1e-9)


def test_co2_per_vehicle_averages_complete_traversals_only():
    scored = pl.DataFrame({"vehicle_id": ["a", "b", "c", "d"], "condition": ["c0"] * 4,
                           "co2_g": [100.0, 140.0, 30.0, 5.0]})
    row = co2_per_vehicle(scored, pl.Series(["a", "b"])).row(0, named=True)
    # c and d are partial (queued at the end, inserted late): averaging them in would make a
    # controller that holds vehicles back look cleaner (68.75 g instead of 120 g).
    assert row["co2_g_per_vehicle"] == pytest.approx(120.0)
    assert row["co2_g"] == pytest.approx(275.0)
    assert (row["vehicles_complete"], row["vehicles_seen"]) == (2, 4)
    assert co2_per_vehicle(scored, []).row(0, named=True)["co2_g_per_vehicle"] is None


def test_other_suites_score_the_headline_block_and_the_default_suite_everything(task):
    # The suites after the first are a sensitivity analysis of the headline (all-weather average,
    # today's ICE fleet): they score those conditions and the ice powertrain only, with values
    # equal to the default-suite scoring of the same (powertrain, condition) under that suite.
    from dataclasses import replace

    wide = replace(
        task,
        conditions=(("c0", 20.0, 50.0), ("c1", -5.0, 70.0)),
        secondary_conditions=(("c0", 20.0, 50.0),),
        powertrains=(("electric", 1.0, 0.0), ("ice", 0.0, 0.0)),
        suites=("neuralmoves", "hbefa4"),
    )
    rows = run_simulation_task(wide)["emissions"]
    keys = set(rows.select("suite", "powertrain", "condition").iter_rows())
    assert keys == {
        ("neuralmoves", p, c) for p in ("electric", "ice") for c in ("c0", "c1")
    } | {("hbefa4", "ice", "c0")}
    alone = run_simulation_task(replace(wide, suites=("hbefa4",), powertrains=(("ice", 0.0, 0.0),),
                                        conditions=(("c0", 20.0, 50.0),)))["emissions"]
    assert rows.filter(pl.col("suite") == "hbefa4")["co2_g_per_vehicle"][0] == pytest.approx(
        alone["co2_g_per_vehicle"][0], rel=1e-12
    )
