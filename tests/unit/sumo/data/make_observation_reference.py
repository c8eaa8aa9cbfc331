"""Record the observations of two seeded SUMO runs as the reference of the observation tests.

Written with the numpy observation builder (first before the Rust kernel replaced it in the
simulation loop; now with its numpy paths, ``../reference_simulation.py``); ``test_control_kernel.py`` replays the same runs and checks that every step's
observations, state arrays and control effects are unchanged. Regenerate only when the
observation definition itself changes on purpose::

    .venv/bin/python tests/unit/sumo/data/make_observation_reference.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from ecorust.sumo import Leg, Scenario, Simulation, default_plan

HERE = Path(__file__).parent
STEPS = 400


def reference_scenarios() -> dict[str, Scenario]:
    """Two runs with multi-lane approaches, turns, junction lanes, and mixed control."""
    four = tuple(Leg(name, 2, 2, 200.0, 13.9, inflow_vph_per_lane=350.0, signal_time_ratio=0.45) for name in "ABCD")
    three = (
        Leg("A", 3, 2, 150.0, 16.7, slope=0.02, inflow_vph_per_lane=300.0, signal_time_ratio=0.5, phase_count=2),
        Leg("B", 1, 1, 120.0, 11.1, inflow_vph_per_lane=250.0, signal_time_ratio=0.3),
        Leg("C", 2, 3, 150.0, 16.7, slope=-0.02, inflow_vph_per_lane=300.0, signal_time_ratio=0.5),
    )
    return {
        # Recorded with the literature IDM drivers (the default before the calibrated posterior), and
        # before commanded vehicles had their IDM acceleration limit lifted (the numpy path never lifts it).
        "four_way": Scenario("ref-4way", four, default_plan(four), penetration=0.6, warmup_steps=0, horizon_steps=STEPS,
                             idm_source="literature", lift_accel_limit=False),
        "three_way": Scenario("ref-3way", three, default_plan(three), penetration=1.0, warmup_steps=0, horizon_steps=STEPS,
                              idm_source="literature", lift_accel_limit=False),
    }


STATE_FIELDS = ("index", "speed_mps", "position_m", "length_m", "lane_key", "lane_index", "lane_count", "role",
                "distance_to_stop_m", "signals", "speed_limit_mps")


def _reference_simulation() -> type[Simulation]:
    """:class:`ReferenceSimulation` of ``../reference_simulation.py`` (the numpy paths)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("reference_simulation", HERE.parent / "reference_simulation.py")
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {HERE.parent / 'reference_simulation.py'}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.ReferenceSimulation


def record(scenario: Scenario, seed: int) -> dict[str, np.ndarray]:
    """Observations, state arrays and ids of every step (concatenated, with per-step counts)."""
    columns: dict[str, list] = {"ids": [], "counts": [], "state_ids": [], "state_counts": [], "values": [],
                                "speed_mps": [], "speed_limit_mps": [], "obs_role": [], "vehicle_class": [],
                                "fuel": [], "model_year": [], **{f"state_{name}": [] for name in STATE_FIELDS}}
    simulation = _reference_simulation()(scenario, f"random:{seed}", record=False)
    simulation.reset(seed)
    try:
        while not simulation.done:
            observation = simulation.observations()
            state = simulation.step_arrays()
            columns["ids"].extend(observation.vehicle_ids)
            columns["counts"].append(len(observation))
            columns["state_ids"].extend(state.vehicle_ids)
            columns["state_counts"].append(len(state))
            columns["values"].append(observation.values)
            for name in ("speed_mps", "speed_limit_mps", "vehicle_class", "fuel", "model_year"):
                columns[name].append(np.asarray(getattr(observation, name)))
            columns["obs_role"].append(observation.role)
            for name in STATE_FIELDS:
                columns[f"state_{name}"].append(getattr(state, name))
            actions = simulation.controller.act(observation.values, observation.vehicle_ids) if len(observation) else None
            simulation.step(actions)
    finally:
        simulation.close()
    out = {}
    for name, parts in columns.items():
        if name in ("ids", "state_ids", "fuel"):
            out[name] = np.array(np.concatenate(parts) if name == "fuel" else parts, dtype=str)
        elif name in ("counts", "state_counts"):
            out[name] = np.array(parts, dtype=np.int64)
        else:
            out[name] = np.concatenate(parts)
    return out


def main() -> int:
    for name, scenario in reference_scenarios().items():
        arrays = record(scenario, seed=5)
        np.savez_compressed(HERE / f"observation_reference_{name}.npz", **arrays)
        print(name, {key: value.shape for key, value in arrays.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
