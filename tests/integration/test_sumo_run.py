"""End-to-end SUMO runs on tiny networks: determinism, conservation, demand, controllers, metrics."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from ecorust.exceptions import SimulationError
from ecorust.sumo import Leg, Scenario, Simulation, SignalPlan, default_plan, run, run_many
from ecorust.sumo.metrics import TRAJECTORY_COLUMNS

SHORT = dict(horizon_steps=240, warmup_steps=20)


def four_way(penetration: float = 0.5, inflow: float = 300.0, **settings) -> Scenario:
    legs = tuple(Leg(name, 1, 1, 120.0, 13.9, slope=0.01, inflow_vph_per_lane=inflow) for name in "ABCD")
    return Scenario("tiny-4way", legs, default_plan(legs), penetration=penetration, **{**SHORT, **settings})


def single_lane(penetration: float = 1.0, **settings) -> Scenario:
    legs = (Leg("A", 1, 0, 400.0, 13.9, inflow_vph_per_lane=200.0), Leg("C", 0, 1, 400.0, 13.9, angle_deg=180.0))
    plan = SignalPlan(groups=(("A",),), greens_s=(30.0,), all_red_s=40.0)
    return Scenario("single-lane", legs, plan, penetration=penetration, **settings)


@pytest.fixture(scope="module")
def human_run():
    return run(four_way(), "human", seed=3, safety=True)


def test_trajectory_schema(human_run):
    frame = human_run.trajectories
    assert tuple(frame.columns) == TRAJECTORY_COLUMNS
    assert frame.schema["vehicle_class"] == pl.Int32 and frame.schema["controlled"] == pl.Boolean
    assert set(frame["segment"].unique()) <= {"approach", "junction", "exit"}
    assert frame["t"].min() >= 10.0  # warm-up excluded
    assert not frame["controlled"].any()  # nobody is controlled under `human`
    assert frame["fuel"].is_in(["gas", "diesel", "electric"]).all()
    assert frame.height > 1000


def test_conservation(human_run):
    metrics = human_run.metrics
    assert metrics["vehicles_loaded"] == metrics["vehicles_arrived"] + metrics["vehicles_running"] + metrics["vehicles_pending"]
    assert metrics["throughput_veh"] > 0


def test_metrics_are_sane(human_run):
    metrics = human_run.metrics
    assert 0.0 <= metrics["queue_ratio_mean"] <= metrics["queue_ratio_max"] <= 1.0
    assert metrics["upstream_wait_s"] >= 0.0
    assert metrics["delay_s"] >= 0.0 and metrics["travel_time_s"] > 0.0
    assert metrics["conflicts"] >= 0 and metrics["deceleration_rate_mps2"] >= 0
    assert human_run.approaches["leg"].to_list() == ["A", "B", "C", "D"]
    assert human_run.emissions is not None and human_run.emissions["co2_g"][0] > 0
    frame = human_run.metrics_frame()
    assert frame.height == 1 and "co2_g_per_vehicle__default" in frame.columns


def test_conflicts_count_each_conflict_once_though_the_device_logs_it_for_both_vehicles(human_run):
    """Every vehicle carries an SSM device, so SUMO logs a conflict once per vehicle: the raw records come in
    mirror pairs, and the `conflicts` / `ttc_severe` metrics count the distinct (vehicle pair, begin) once."""
    from collections import Counter

    from ecorust.sumo.metrics import SEVERE_TTC_S

    records = human_run.conflicts
    assert records is not None and records.height > 0
    pairs = Counter((min(e, f), max(e, f), b) for e, f, b in records.select("ego", "foe", "begin").iter_rows())
    assert max(pairs.values()) <= 2 and sum(n == 2 for n in pairs.values()) > 0.9 * len(pairs)
    assert human_run.metrics["conflicts"] == len(pairs)
    severe = {(min(e, f), max(e, f), b) for e, f, b, ttc in records.select("ego", "foe", "begin", "ttc_s").iter_rows()
              if ttc == ttc and ttc < SEVERE_TTC_S}
    assert human_run.metrics["ttc_severe"] == len(severe)


def test_same_seed_identical_trajectories(human_run):
    again = run(four_way(), "human", seed=3, safety=True)
    assert again.trajectories.equals(human_run.trajectories)
    other = run(four_way(), "human", seed=4, safety=False, score_emissions=False)
    assert not other.trajectories.equals(human_run.trajectories)


def test_glosa_at_zero_penetration_equals_human():
    human = run(four_way(penetration=0.0), "human", seed=1, safety=False, score_emissions=False)
    glosa = run(four_way(penetration=0.0), "glosa", seed=1, safety=False, score_emissions=False)
    assert glosa.trajectories.equals(human.trajectories)


def test_inflow_realised_within_poisson_error():
    scenario = four_way(penetration=0.0, inflow=400.0, horizon_steps=1200)
    result = run(scenario, "human", seed=11, safety=False, score_emissions=False)
    vehicles = result.vehicles
    expected = 400.0 * scenario.duration_s / 3600.0  # per approach (1 lane)
    for leg in "ABCD":
        count = vehicles.filter(pl.col("origin") == leg).height
        assert abs(count - expected) <= 4 * math.sqrt(expected), (leg, count, expected)
        inserted = vehicles.filter((pl.col("origin") == leg) & pl.col("actual_depart_s").is_not_null()).height
        assert inserted >= count - 4  # undersaturated: (almost) everybody got in
    shares = vehicles.group_by("turn").len().to_dict(as_series=False)
    shares = dict(zip(shares["turn"], shares["len"]))
    assert shares["straight"] > 0.8 * vehicles.height


def test_glosa_lowers_co2_on_an_undersaturated_single_lane():
    human = glosa = 0.0
    for seed in (0, 1):
        human += run(single_lane(horizon_steps=800), "human", seed, safety=False).emissions["co2_g_per_vehicle"][0]
        glosa += run(single_lane(horizon_steps=800), "glosa", seed, safety=False).emissions["co2_g_per_vehicle"][0]
    assert glosa < human


def test_stepping_api_with_observations_and_actions():
    simulation = Simulation(four_way(penetration=1.0, horizon_steps=120), "random:0")
    try:
        simulation.reset(5)
        seen = 0
        while not simulation.done:
            observation = simulation.observations()
            assert observation.values.shape[0] == len(observation.vehicle_ids)
            assert np.isfinite(observation.values).all()
            if len(observation):
                assert observation.values.min() >= -1.0 and observation.values.max() <= 2.0
            seen += len(observation)
            actions = {vehicle_id: -1.0 for vehicle_id in observation.vehicle_ids[::2]}  # the rest: SUMO
            simulation.step(actions)
        assert seen > 0
        result = simulation.finish(score_emissions=False)
        assert result.trajectories["controlled"].any()
        # never faster than the speed limit
        assert result.trajectories["speed"].max() <= 13.9 + 1e-6
    finally:
        simulation.close()
    assert not simulation.directory.exists()  # temporary files removed


def test_one_simulation_per_process():
    first = Simulation(four_way(horizon_steps=20), "human")
    second = Simulation(four_way(horizon_steps=20), "human")
    try:
        first.reset(0)
        with pytest.raises(SimulationError, match="one simulation per process"):
            second.reset(0)
    finally:
        first.close()
        second.close()


def test_sumo_failure_is_a_simulation_error_with_key(tmp_path):
    import re

    from ecorust.sumo import build_network

    legs = (Leg("A", 1, 1, 100.0, 10.0, inflow_vph_per_lane=500.0), Leg("C", 1, 1, 100.0, 10.0, angle_deg=180.0))
    info = build_network(legs, tmp_path)
    # The roles still read, but SUMO rejects the lane geometry when it loads the network.
    text = re.sub(r'(<lane id="A2TL_0"[^>]*shape=")[^"]*"', r'\1garbage"', info.net_file.read_text(), count=1)
    broken = tmp_path / "broken.net.xml"
    broken.write_text(text)
    with pytest.raises(SimulationError) as caught:
        run(Scenario("broken-net", legs, net_file=broken, **SHORT), "human", 0)
    assert caught.value.scenario_key == "broken-net" and caught.value.sim_time_s == 0.0


def test_batch_records_failures_and_continues(tmp_path):
    broken = tmp_path / "net.net.xml"
    broken.write_text("<net/>")
    bad = Scenario("bad", (Leg("A", 1, 0, 100.0, 10.0),), net_file=broken, **SHORT)
    results = run_many([(bad, "human", 0), (four_way(horizon_steps=40), "human", 0)], safety=False, score_emissions=False)
    assert results[0].failed and results[0].error
    assert not results[1].failed and results[1].metrics["vehicles_loaded"] > 0


def test_glosa_advises_at_the_control_active_light_only():
    """SUMO's GLOSA device advises at every light it approaches; ecorust's ``glosa`` only at ``TL``.

    On a feeder (before the ghost neighbour's light) a speed factor of exactly ``max_speedfactor``
    is the device's "speed up for the ghost's green" advice: it appears under ``glosa:ghosts=1``
    and never under plain ``glosa``, which still advises on the approaches to ``TL``.
    """
    import re

    import libsumo

    feeder = re.compile(r"^[A-F][ABC]2[A-F]$")
    seen: dict[str, dict[str, int]] = {}
    for spec in ("glosa:max_speedfactor=1.3", "glosa:max_speedfactor=1.3,ghosts=1"):
        simulation = Simulation(four_way(penetration=1.0, inflow=500.0, horizon_steps=600), spec)
        counts = {"feeder": 0, "approach": 0}
        try:
            simulation.reset(2)
            while not simulation.done:
                for vehicle in libsumo.vehicle.getIDList():
                    if abs(libsumo.vehicle.getSpeedFactor(vehicle) - 1.3) < 1e-9:
                        road = libsumo.vehicle.getRoadID(vehicle)
                        if feeder.match(road):
                            counts["feeder"] += 1
                        elif road.endswith("2TL"):
                            counts["approach"] += 1
                simulation.step()
        finally:
            simulation.close()
        seen[spec] = counts
    scoped, everywhere = seen["glosa:max_speedfactor=1.3"], seen["glosa:max_speedfactor=1.3,ghosts=1"]
    assert scoped["feeder"] == 0 and scoped["approach"] > 0, seen
    assert everywhere["feeder"] > 0, seen
