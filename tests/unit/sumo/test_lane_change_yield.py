"""Controlled vehicles yield to a strategic lane change they block (``Scenario.yield_to_lane_changes``).

Salt Lake City intersection 21 (embedded dataset), peak, 100 % `plan`: approach A has a shared
straight/right lane and a left-only lane. Straight-going vehicles that end up in the left lane must
change right into a standing queue of controlled vehicles. A set speed ignores SUMO's cooperative
lane changing, so before the rule that queue never let them in: they stood at the head of the
left lane, and no left-turner of A left the intersection in 300 s (human drivers: all of them).
"""

from __future__ import annotations

from dataclasses import replace

import polars as pl

from ecorust.sumo import dataset_scenario, run


def _left_turners_of_a(result) -> tuple[int, int]:
    """Left-turners entering approach A: how many, and how many reached the exit (trajectories)."""
    left = result.vehicles.filter(pl.col("turn") == "left").select("vehicle_id")
    seen = (result.trajectories.join(left, on="vehicle_id")
            .group_by("vehicle_id").agg(leg=pl.col("leg").first(), exited=(pl.col("segment") == "exit").any())
            .filter(pl.col("leg") == "A"))
    return seen.height, int(seen["exited"].sum())


def test_controlled_queue_lets_a_blocked_lane_change_in():
    # The lock was found with controlled vehicles that accelerated no faster than the human IDM (before
    # `Scenario.lift_accel_limit`); their queue discharges slowly enough to keep it locked.
    scenario = dataset_scenario("salt-lake-city", "21", hour="peak", penetration=1.0, horizon_steps=600,
                                lift_accel_limit=False)
    human = run(scenario, "human", 0, safety=False, score_emissions=False)
    yielding = run(scenario, "plan", 0, safety=False, score_emissions=False)
    locked = run(replace(scenario, yield_to_lane_changes=False), "plan", 0, safety=False, score_emissions=False)
    lifted = run(replace(scenario, lift_accel_limit=True), "plan", 0, safety=False, score_emissions=False)
    seen_h, exited_h = _left_turners_of_a(human)
    seen_y, exited_y = _left_turners_of_a(yielding)
    seen_l, exited_l = _left_turners_of_a(locked)
    assert seen_h >= 5 and seen_y >= 5 and seen_l >= 5, (seen_h, seen_y, seen_l)
    # Human drivers cooperate: the left lane flows. Controlled ones now do too; without the rule
    # the left lane was locked.
    assert exited_h >= seen_h - 1
    assert exited_y >= seen_y - 1, (exited_y, seen_y)
    assert exited_l <= seen_l // 2, (exited_l, seen_l)
    # With the default lift the rule still lets them in.
    seen_f, exited_f = _left_turners_of_a(lifted)
    assert seen_f >= 5 and exited_f >= seen_f - 1, (exited_f, seen_f)
    # The rule only acts where a lane change is blocked: same seed, same run.
    again = run(scenario, "plan", 0, safety=False, score_emissions=False)
    assert again.trajectories.equals(yielding.trajectories)
