"""The compiled observation kernel against the numpy observation builder it replaced.

``data/observation_reference_*.npz`` were recorded by ``data/make_observation_reference.py``
with the numpy builder (before the kernel existed): every step's observations, state arrays and
ids of two seeded runs with random control (multi-lane approaches, turns, junction lanes, mixed
penetration, lane-change hand-overs). Replaying the runs must give the same numbers: control
effects included, since every step's targets feed the next step's state.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from ecorust.control.observation import FEATURES
from ecorust.sumo import Simulation

HERE = Path(__file__).parent
DATA = HERE / "data"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


reference = _load("make_observation_reference", DATA / "make_observation_reference.py")
#: :class:`ReferenceSimulation`: the numpy paths the kernel replaced (the test oracle).
ReferenceSimulation = _load("reference_simulation", HERE / "reference_simulation.py").ReferenceSimulation


def simulation_class(use_kernel: bool) -> type[Simulation]:
    return Simulation if use_kernel else ReferenceSimulation


def replay(name: str, use_kernel: bool):
    """Re-run a recorded scenario and yield (step, observation, state) with the stored ones."""
    recorded = np.load(DATA / f"observation_reference_{name}.npz")
    scenario = reference.reference_scenarios()[name]
    simulation = simulation_class(use_kernel)(scenario, "random:5", record=False)
    simulation.reset(5)
    offsets = np.concatenate([[0], np.cumsum(recorded["counts"])])
    state_offsets = np.concatenate([[0], np.cumsum(recorded["state_counts"])])
    try:
        step = 0
        while not simulation.done:
            observation = simulation.observations()
            state = simulation.step_arrays()
            rows = slice(offsets[step], offsets[step + 1])
            state_rows = slice(state_offsets[step], state_offsets[step + 1])
            yield step, observation, state, recorded, rows, state_rows
            actions = simulation.controller.act(observation.values, observation.vehicle_ids) if len(observation) else None
            simulation.step(actions)
            step += 1
    finally:
        simulation.close()


def check_run(name: str, use_kernel: bool) -> int:
    checked = 0
    for step, observation, state, recorded, rows, state_rows in replay(name, use_kernel):
        assert observation.vehicle_ids == recorded["ids"][rows].tolist(), f"step {step}: controlled vehicles"
        assert observation.values.dtype == np.float32
        expected = recorded["values"][rows]
        if not np.array_equal(observation.values, expected):
            row, column = np.argwhere(observation.values != expected)[0]
            raise AssertionError(
                f"step {step}, vehicle {observation.vehicle_ids[row]}, feature {FEATURES[column]}: "
                f"{observation.values[row, column]!r} != recorded {expected[row, column]!r}"
            )
        for field, key in (("speed_mps", "speed_mps"), ("speed_limit_mps", "speed_limit_mps"), ("role", "obs_role"),
                           ("vehicle_class", "vehicle_class"), ("model_year", "model_year")):
            assert np.array_equal(getattr(observation, field), recorded[key][rows]), f"step {step}: {field}"
        assert np.asarray(observation.fuel, dtype=str).tolist() == recorded["fuel"][rows].tolist()
        assert state.vehicle_ids == recorded["state_ids"][state_rows].tolist(), f"step {step}: state ids"
        for field in reference.STATE_FIELDS:
            value = getattr(state, field)
            assert value.dtype == recorded[f"state_{field}"].dtype, f"step {step}: {field} dtype"
            assert np.array_equal(value, recorded[f"state_{field}"][state_rows]), f"step {step}: {field}"
        checked += len(observation)
    return checked


@pytest.mark.parametrize("name", ["four_way", "three_way"])
def test_kernel_reproduces_recorded_numpy_observations(name):
    assert check_run(name, use_kernel=True) > 5000


def test_numpy_reference_path_still_matches_the_record():
    assert check_run("three_way", use_kernel=False) > 5000


def test_repeated_calls_in_one_step_return_fresh_arrays():
    scenario = reference.reference_scenarios()["four_way"]
    with Simulation(scenario, "random:1", record=False) as simulation:
        simulation.reset(1)
        simulation.advance(60)
        simulation.step(None)
        first = simulation.observations()
        assert len(first) > 0
        first.values[:] = -1.0
        second = simulation.observations()
        assert (second.values >= -0.5).all() and second.vehicle_ids == first.vehicle_ids
        state = simulation.step_arrays()
        state.speed_mps[:] = -1.0
        assert (simulation.step_arrays().speed_mps >= 0.0).all()
        simulation.step(np.zeros(len(second)))
        simulation.step(None)  # a step without observations() first accepts no actions
        with pytest.raises(Exception, match="observations"):
            simulation.step(np.zeros(1))


def test_mapping_actions_and_releases_match_the_numpy_path():
    """``step({id: a})`` with vehicles left out (released to SUMO) acts the same on both paths."""
    scenario = reference.reference_scenarios()["four_way"]
    runs = []
    for use_kernel in (True, False):
        simulation = simulation_class(use_kernel)(scenario, "random:2", record=False)
        simulation.reset(2)
        rng = np.random.default_rng(2)
        seen = []
        try:
            for _ in range(200):
                observation = simulation.observations()
                seen.append((observation.vehicle_ids, observation.values))
                ids = observation.vehicle_ids
                accelerations = rng.uniform(-3.0, 2.0, len(ids))
                simulation.step({vehicle_id: a for k, (vehicle_id, a) in enumerate(zip(ids, accelerations)) if k % 3})
        finally:
            simulation.close()
        runs.append(seen)
    assert sum(len(ids) for ids, _ in runs[0]) > 800
    for (ids_kernel, values_kernel), (ids_numpy, values_numpy) in zip(*runs):
        assert ids_kernel == ids_numpy and np.array_equal(values_kernel, values_numpy)
