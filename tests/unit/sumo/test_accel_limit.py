"""A commanded acceleration is executed up to the controller's bound (``Scenario.lift_accel_limit``).

SUMO's safe speed (speed-mode bit 0, kept on for controlled vehicles) is the car-following model's
next speed. Under IDM that speed never accelerates faster than the vehicle type's ``accel``
(0.745 m/s² for the calibrated cars), so before the lift a vehicle told to accelerate at 2 m/s²
accelerated at most at its human IDM rate. The expectation is kinematic: a vehicle alone on its
lane, commanded ``a`` for a step of ``dt``, gains ``a·dt`` of speed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from ecorust.control.observation import FEATURES
from ecorust.sumo import Leg, Scenario, Simulation
from ecorust.sumo.signal import default_plan

COMMAND = 2.0
LIMIT = 13.9
DISTANCE = FEATURES.index("distance_to_stop")


def _scenario() -> Scenario:
    # Sparse demand (one vehicle every ~18 s on A) and a long green: vehicles drive alone.
    legs = (
        Leg("A", 1, 1, 600.0, LIMIT, inflow_vph_per_lane=200.0, signal_time_ratio=0.8),
        Leg("B", 1, 1, 300.0, LIMIT, angle_deg=90.0, inflow_vph_per_lane=30.0, signal_time_ratio=0.2),
    )
    return Scenario("accel-limit", legs, default_plan(legs), penetration=1.0, warmup_steps=0, horizon_steps=600)


def _drive(scenario: Scenario) -> tuple[np.ndarray, dict[str, float], dict[str, float]]:
    """Brake each controlled vehicle to below 2 m/s on its approach, then command ``COMMAND``.

    Returns the speed gains per step (m/s²) while accelerating on the approach more than 50 m before
    the stop line, between 2 m/s and 40 % of the limit (where IDM's free-road factor 1 − (v/v0)⁴ is
    above 0.97), each commanded vehicle's type ``accel`` when first seen, and after all
    vehicles are released."""
    gains: list[float] = []
    own: dict[str, float] = {}
    accelerating: set[str] = set()
    previous: dict[str, float] = {}
    with Simulation(scenario, "random:0", record=False) as simulation:
        simulation.reset(0)
        vehicle = simulation._sumo.vehicle
        dt = scenario.step_s
        while simulation.step_index < 500:
            observation = simulation.observations()
            actions = np.zeros(len(observation))
            for row, vehicle_id in enumerate(observation.vehicle_ids):
                speed = float(observation.speed_mps[row])
                own.setdefault(vehicle_id, vehicle.getAccel(vehicle_id))
                approaching = observation.role[row] == 0
                far = observation.values[row, DISTANCE] * 750.0 > 50.0  # not yet braking for the light
                if vehicle_id in accelerating and approaching and far and 2.0 < previous.get(vehicle_id, 0.0) < 0.4 * LIMIT:
                    gains.append((speed - previous[vehicle_id]) / dt)
                if approaching and speed < 2.0:
                    accelerating.add(vehicle_id)
                actions[row] = COMMAND if vehicle_id in accelerating else -3.0
                previous[vehicle_id] = speed
            simulation.step(actions)
        simulation.step(None)  # every vehicle back to SUMO
        after = {vehicle_id: vehicle.getAccel(vehicle_id) for vehicle_id in own if vehicle_id in vehicle.getIDList()}
    return np.asarray(gains), own, after


def test_commanded_acceleration_is_executed_and_the_type_accel_restored():
    lifted, own, after = _drive(_scenario())
    assert len(lifted) >= 20, len(lifted)
    # Alone on the lane, the command is what the vehicle does, less IDM's free-road factor
    # 1 − (v/v0)⁴ at the lifted `accel`: a few per cent in this window.
    assert np.all(np.abs(lifted - COMMAND) < 0.1), np.round(lifted, 3)
    assert lifted.mean() > 0.97 * COMMAND
    # Released, a vehicle drives with its own IDM acceleration again.
    assert after and all(abs(after[v] - own[v]) < 1e-9 for v in after), (own, after)
    assert max(own.values()) < COMMAND

    capped, own_capped, _ = _drive(replace(_scenario(), lift_accel_limit=False))
    assert len(capped) >= 20
    # Without the lift the IDM safe speed caps the acceleration at the type's `accel`.
    assert capped.max() <= max(own_capped.values()) + 1e-6, (capped.max(), max(own_capped.values()))
    assert capped.mean() < 0.5 * COMMAND


def _brisk(spec: str) -> tuple[np.ndarray, list[tuple[str, float, float]], float]:
    """Run ``spec`` (a ``brisk`` controller) and check every vehicle's IDM ``accel`` each step.

    Returns the speed gains per step (m/s²) of the observed vehicles between 0.5 m/s and 40 % of
    the limit, the vehicles whose ``accel`` differed from the expectation (id, found, expected)
    and the largest calibrated ``accel``. Expected: the controller's ``accel`` for the vehicles
    observed in the step just run, the calibrated one of the demand table (the route file's three
    decimals) for every other vehicle in the network."""
    scenario = _scenario()
    gains: list[float] = []
    wrong: list[tuple[str, float, float]] = []
    with Simulation(scenario, spec, record=False) as simulation:
        simulation.reset(0)
        target = simulation.controller.idm_accel_mps2
        table = simulation.demand.vehicles
        own = {vehicle_id: round(accel, 3) for vehicle_id, accel in zip(table["vehicle_id"], table["accel_mps2"])}
        vehicle = simulation._sumo.vehicle
        previous: dict[str, float] = {}
        dt = scenario.step_s
        while simulation.step_index < 500:
            observation = simulation.observations()
            observed = set(observation.vehicle_ids)
            for row, vehicle_id in enumerate(observation.vehicle_ids):
                speed = float(observation.speed_mps[row])
                if 0.5 < previous.get(vehicle_id, 0.0) < 0.4 * LIMIT:
                    gains.append((speed - previous[vehicle_id]) / dt)
                previous[vehicle_id] = speed
            simulation.step(simulation.controller.act(observation.values, observation.vehicle_ids))
            for vehicle_id in vehicle.getIDList():
                expected = target if vehicle_id in observed else own[vehicle_id]
                found = vehicle.getAccel(vehicle_id)
                if abs(found - expected) > 1e-9:
                    wrong.append((vehicle_id, found, expected))
    return np.asarray(gains), wrong, max(own.values())


def test_brisk_drives_idm_with_its_accel_while_observed_and_restores_the_own():
    gains, wrong, calibrated = _brisk("brisk")
    assert not wrong, wrong[:5]
    # IDM never accelerates faster than its `accel`; a leader departing from the stop line
    # alone comes close to it (free-road factor 1 − (v/v0)⁴ ≥ 0.97 in this speed window).
    assert gains.max() <= 2.0 + 1e-6
    assert gains.max() > 0.9 * 2.0 > calibrated

    gains, wrong, calibrated = _brisk("brisk:accel=1.2")
    assert not wrong, wrong[:5]
    assert calibrated < 0.9 * 1.2 < gains.max() <= 1.2 + 1e-6


def test_brisk_spec_errors_name_the_setting():
    import pytest
    from ecorust.control import get_controller
    from ecorust.exceptions import ConfigError

    assert get_controller("brisk").idm_accel_mps2 == 2.0
    assert get_controller("brisk:accel=1.5").name == "brisk:accel=1.5"
    with pytest.raises(ConfigError, match="accel"):
        get_controller("brisk:accel=0")
    with pytest.raises(ConfigError, match="unknown setting `speed`"):
        get_controller("brisk:speed=1")
