"""Residual policies on controller ``plan``: a zero network drives exactly like ``plan``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ecorust.control import FEATURES
from ecorust.exceptions import ConfigError
from ecorust.rl.policy import POLICY_FORMAT, Policy
from ecorust.rl.residual import ResidualBase, plan_corrected, residual_kind


@pytest.fixture(scope="module")
def sumo_available():
    import libsumo  # noqa: F401  # a mandatory dependency: a broken install fails here, never skips


def _zero_policy(residual_on: str, path=None) -> Policy:
    """A policy whose network outputs exactly 0 (one linear layer of zeros)."""
    metadata = {"action": {"max_accel_mps2": 2.0, "max_decel_mps2": 3.0, "residual_on": residual_on}}
    return Policy([np.zeros((1, len(FEATURES)))], [np.zeros(1)], metadata, path)


def _scenario(steps: int = 200):
    from ecorust.sumo import Leg, Scenario
    from ecorust.sumo.signal import default_plan

    legs = (
        Leg("A", 1, 1, 250.0, 13.9, inflow_vph_per_lane=600.0, signal_time_ratio=0.4),
        Leg("B", 1, 1, 250.0, 13.9, angle_deg=90.0, inflow_vph_per_lane=300.0, signal_time_ratio=0.4),
        Leg("C", 2, 2, 250.0, 13.9, angle_deg=180.0, inflow_vph_per_lane=500.0, signal_time_ratio=0.4),
    )
    return Scenario("residual-plan", legs, default_plan(legs), penetration=1.0, horizon_steps=steps)


def test_plan_correction_adds_in_acceleration_space_and_clips():
    got = plan_corrected(np.array([1.5, -1.0, 0.3, 1.0, np.nan]), np.array([0.5, -0.5, 0.0, np.nan, 0.2]))
    # 1.5 + 0.5·2 = 2.5 → 2 (bound); −1 − 0.5·3 = −2.5; 0.3 + 0; NaN correction counts as 0; NaN plan stays NaN.
    np.testing.assert_allclose(got, [2.0, -2.5, 0.3, 1.0, np.nan])
    assert residual_kind("plan:replan=1") == "plan" and residual_kind("anticipate") == "anticipate" and residual_kind(None) is None
    with pytest.raises(ConfigError, match="unknown rule"):
        residual_kind("glide")
    with pytest.raises(ConfigError):
        ResidualBase("plan:nope=1")


def test_a_plan_residual_policy_needs_its_controller():
    with pytest.raises(ConfigError, match="simulation"):
        _zero_policy("plan").act(np.zeros((1, len(FEATURES)), np.float32))


def _speeds(simulation) -> dict[tuple[int, str], float]:
    state = simulation.step_arrays()
    return {(simulation.step_index, v): float(s) for v, s in zip(state.vehicle_ids, state.speed_mps)}


def test_rl_residual_env_on_plan_with_zero_actions_is_controller_plan(sumo_available):
    """The environment's residual on `plan` with zero actions = controller `plan` on the same run."""
    from ecorust.control.plan import PlanController
    from ecorust.rl.env import EcoDrivingEnv, _ExternalController
    from ecorust.sumo.simulation import Simulation

    env = EcoDrivingEnv(21, "pi1", residual_on="plan", horizon_steps=120, warmup_steps=20)
    try:
        env.reset(seed=3, options={"environment": 1000})
        scenario, seed = env.simulation.scenario, env.simulation_seed
        got: dict[tuple[int, str], float] = {}
        acted = 0
        while env.agents:
            acted += len(env.agents)
            env.step({a: np.zeros(1, np.float32) for a in env.agents})
            if env.simulation is not None and not env.simulation.done:
                got.update(_speeds(env.simulation))
    finally:
        env.close()
    assert acted > 100

    # The same run driven by controller `plan` directly, as the environment drives it.
    want: dict[tuple[int, str], float] = {}
    with Simulation(scenario, _ExternalController(), record=False) as simulation:
        simulation.reset(seed=seed)
        simulation.advance(20)
        planner = PlanController()
        planner.reset(seed, {"simulation": simulation})
        while not simulation.done:
            observed = simulation.observations()
            simulation.step(planner.act(observed.values, observed.vehicle_ids) if len(observed) else None)
            if not simulation.done:
                want.update(_speeds(simulation))
    common = sorted(set(got) & set(want))
    assert len(common) > 0.9 * max(len(got), 1) and len(got) > 100
    assert [got[k] for k in common] == [want[k] for k in common]


def test_policy_residual_on_plan_with_a_zero_network_reproduces_plan(sumo_available, tmp_path):
    """`policy:PATH` and `policy:auto` with zero residual networks on `plan` give plan's run to the bit."""
    from ecorust import scenarios
    from ecorust.rl.controller import AutoPolicyController, PolicyController
    from ecorust.sumo import run
    from safetensors.numpy import save_file

    scenario = _scenario()
    reference = run(scenario, "plan", seed=1, safety=False)
    single = run(scenario, PolicyController(_zero_policy("plan")), seed=1, safety=False)
    # policy:auto with the 1-lane class (A, B) shipped as a zero residual on `plan`; the 2-lane
    # class (C) has no policy and is driven by `plan` itself.
    name = scenarios.partition_name(int(scenarios.partition_of(1, 3, 1.0, strict=True)))
    folder = tmp_path / name / "pi1"
    folder.mkdir(parents=True)
    zero = _zero_policy("plan")
    tensors = {"actor.0.weight": zero.weights[0].astype(np.float32), "actor.0.bias": zero.biases[0].astype(np.float32)}
    save_file(tensors, str(folder / "policy.safetensors"))
    (folder / "policy.json").write_text(json.dumps({"format": POLICY_FORMAT, "layers": [[1, len(FEATURES)]], **zero.metadata}))
    (tmp_path / "selection.json").write_text(json.dumps({"pi1": [name], "pi2": []}))
    auto = run(scenario, AutoPolicyController("pi1", tmp_path), seed=1, safety=False)
    columns = ["vehicle_id", "t", "speed", "accel"]
    expected = reference.trajectories.select(columns).sort("vehicle_id", "t")
    assert expected.height > 500
    for result in (single, auto):
        assert result.trajectories.select(columns).sort("vehicle_id", "t").equals(expected)
    # A non-zero correction changes the run.
    pushed = _zero_policy("plan")
    pushed.biases[0][:] = -0.3
    assert not run(scenario, PolicyController(pushed), seed=1, safety=False).trajectories.select(columns).sort("vehicle_id", "t").equals(expected)


def test_evaluation_intervals_known_answers():
    """Every environment cut by exactly 10 % (reference 5 %): the point and both bounds are 10 (and +5 points)."""
    import polars as pl

    from ecorust.rl.evaluate import evaluation_intervals

    rows = []
    for environment, base in enumerate([100.0, 200.0, 150.0, 120.0]):
        for seed in range(2):
            for label, factor, through in (("human", 1.0, 1000.0), ("plan", 0.95, 1010.0), ("pi1", 0.9, 990.0)):
                rows.append({"environment": environment, "seed": seed, "controller": label, "co2_g_per_vehicle": base * factor,
                             "throughput_vph": through, "failed": False})
    table = evaluation_intervals(pl.DataFrame(rows), reference="plan").sort("controller")
    pi1 = table.row(0, named=True)
    assert pi1["controller"] == "pi1"
    assert pi1["co2_cut_pct"] == pytest.approx(10.0) and pi1["co2_cut_low"] == pytest.approx(10.0) and pi1["co2_cut_high"] == pytest.approx(10.0)
    assert pi1["minus_reference_pts"] == pytest.approx(5.0) and pi1["minus_reference_low"] == pytest.approx(5.0)
    assert pi1["throughput_pct"] == pytest.approx(-1.0) and table.row(1, named=True)["throughput_pct"] == pytest.approx(1.0)
    # Environments that differ: the interval is wide enough to hold the point, and a failed run is left out.
    rows[0]["co2_g_per_vehicle"], rows[-1]["failed"] = 50.0, True
    spread = evaluation_intervals(pl.DataFrame(rows), reference=None).filter(pl.col("controller") == "pi1").row(0, named=True)
    assert spread["co2_cut_low"] <= spread["co2_cut_pct"] <= spread["co2_cut_high"] and "minus_reference_pts" not in spread
