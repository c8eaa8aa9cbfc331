"""The offline per-vehicle optimum (:mod:`ecorust.control.optimum`) against known answers."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import polars as pl
import pytest

from ecorust.control.optimum import optimum_summary, per_vehicle_optimum, profile_co2


def _recorded(speed_of_t, approach_m: float = 400.0, after_m: float = 250.0, dt: float = 0.5, limit: float = 15.0):
    """A recorded run of one 2015 gasoline car: ``speed_of_t`` on the approach, then a 1.5 m/s²
    departure to the limit (what a SimulationResult carries, built by hand)."""
    t, d, v = 0.0, 0.0, speed_of_t(0.0)
    rows = []
    while d < approach_m + after_m:
        segment = "approach" if d < approach_m else ("junction" if d < approach_m + 20 else "departure")
        v_next = speed_of_t(t + dt) if d < approach_m else min(limit, v + 1.5 * dt)
        rows.append({"vehicle_id": "v1", "t": t, "speed": v, "accel": (v_next - v) / dt, "segment": segment})
        d += 0.5 * (v + v_next) * dt
        t, v = t + dt, v_next
    trajectories = pl.DataFrame(rows).with_columns(grade=pl.lit(0.0), vehicle_class=pl.lit(21), fuel=pl.lit("gas"),
                                                   model_year=pl.lit(2015))
    vehicles = pl.DataFrame({"vehicle_id": ["v1"], "complete": [True], "vehicle_class": [21], "fuel": ["gas"],
                             "model_year": [2015], "speed_limit_mps": [limit], "origin": ["A"]})
    return SimpleNamespace(trajectories=trajectories, vehicles=vehicles)


def test_profile_co2_integrates_a_flat_table_and_idles_a_stop():
    table = np.full((40, 25), 2.0)
    grams, seconds = profile_co2(table, np.array([100.0, 50.0, 0.0, -50.0]), np.array([10.0, 10.0, 10.0, 10.0]), until_m=25.0)
    assert (grams, seconds) == pytest.approx((25.0, 12.5))
    # Decelerate 10 → 0 over 50 m (10 s), stand, cross at 30 s: 20 s of idling at the table's rate.
    grams, seconds = profile_co2(table, np.array([50.0, 0.0]), np.array([10.0, 0.0]), arrival_s=30.0)
    assert (grams, seconds) == pytest.approx((60.0, 30.0))


def test_a_steady_human_is_already_optimal_and_a_wasteful_one_is_not():
    from ecorust.control.plan import PlanSettings

    # The known answer is about the approach: with the 1-m/s² departure stretch (112 m to 15 m/s) the
    # recorded 1.5-m/s² departure is about as cheap as the DP's. (On the default 0.5-m/s² stretch,
    # 225 m, the DP also departs 2 % cheaper than the recorded departure: 114.4 against 116.7 g.)
    settings = PlanSettings(departure_accel=1.0)
    steady = per_vehicle_optimum(_recorded(lambda t: 10.0), settings=settings).row(0, named=True)
    # Constant speed to a crossing at that speed is the minimum on a convex rate surface: the DP
    # (1 m/s, 20 stages) gets within 1 % of it, never far above.
    assert steady["kind"] == "glide"
    assert steady["optimum_g"] == pytest.approx(steady["human_g"], rel=0.01)
    # Same crossing time, ±5 m/s speed oscillation every 20 s: the optimum drives it steadily.
    wasteful = per_vehicle_optimum(_recorded(lambda t: 10 + 5 * math.sin(2 * math.pi * t / 20)),
                                   settings=settings).row(0, named=True)
    assert wasteful["optimum_g"] < 0.8 * wasteful["human_g"]
    assert wasteful["crossing_s"] == pytest.approx(steady["crossing_s"], abs=1.0)
    summary = optimum_summary(per_vehicle_optimum(_recorded(lambda t: 10 + 5 * math.sin(2 * math.pi * t / 20))))
    assert summary["vehicles"] == 1 and summary["saving_stretch_pct"] > 20
    assert 0 < summary["saving_pct"] < summary["saving_stretch_pct"]


def test_optimum_on_a_real_human_run():
    from ecorust.sumo import dataset_scenario, run

    scenario = dataset_scenario("salt-lake-city", "3", penetration=0.0, horizon_steps=300)
    result = run(scenario, "human", seed=0, safety=False, score_emissions=False)
    frame = per_vehicle_optimum(result)
    complete = result.vehicles.filter(pl.col("complete")).height
    assert 0 < frame.height <= complete
    assert (frame["crossing_s"] > 0).all() and (frame["stretch_m"] >= frame["entry_distance_m"]).all()
    assert (frame["entry_distance_m"] <= 750.0 + 1e-9).all()
    assert (frame["human_g"] > 0).all() and (frame["optimum_g"] > 0).all()
    assert (frame["human_total_g"] >= frame["human_g"] - 1e-9).all()
    assert set(frame["kind"].unique().to_list()) <= {"free", "glide", "stop"}
    summary = optimum_summary(frame)
    assert math.isfinite(summary["saving_pct"])
    assert per_vehicle_optimum(result).equals(frame)  # deterministic
    # The optimum minimises CO2 alone: the online planner's stop penalty is off in it, and a
    # penalty can only make its profiles dearer in total.
    from ecorust.control.plan import PlanSettings

    assert per_vehicle_optimum(result, settings=PlanSettings(stop_penalty=0.0)).equals(frame)
    penalised = per_vehicle_optimum(result, settings=PlanSettings(stop_penalty=60.0))
    assert penalised["optimum_g"].sum() >= frame["optimum_g"].sum() * (1 - 1e-3)


def test_best_known_profile_is_never_worse_than_the_human_one():
    frame = per_vehicle_optimum(_recorded(lambda t: 10.0))
    assert (frame["best_g"] <= frame["human_g"]).all() and (frame["best_g"] <= frame["optimum_g"]).all()
    summary = optimum_summary(frame)
    assert summary["saving_best_pct"] >= max(summary["saving_pct"], 0.0) - 1e-12
