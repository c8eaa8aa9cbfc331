"""The multi-agent eco-driving environment on SUMO (PettingZoo Parallel API).

Each episode samples one synthetic environment from the partition's training grid
(:func:`ecorust.scenarios.training_grid`, DESIGN §4), builds it with
:func:`ecorust.sumo.scenario.training_scenario` and runs it in a :class:`ecorust.sumo.Simulation`
(one libsumo per process). Agents are the eco-driving (controlled) vehicles present on the
modeled approaches; they appear when they enter and leave when they exit the outgoing approach.
The vectorised single-policy wrapper is :class:`ecorust.rl.vector.AgentVectorEnv`.

Observation
    The study's per-vehicle observation of :mod:`ecorust.control.observation` (41 features,
    already normalised there; :data:`FEATURE_BOUNDS` lists each feature's range, which is the
    observation space).
Critic observation (``infos[agent]["critic_observation"]``, centralised training)
    Context of the ego's whole edge (all vehicles, human ones included), :data:`CRITIC_FEATURES`:
    0 ``edge_density`` vehicles × 7.5 m / (lane length × lanes), clipped to [0, 1.5];
    1 ``edge_mean_speed`` mean speed / speed limit, [0, 1.5];
    2 ``edge_halting_share`` share of vehicles slower than 1 m/s, [0, 1];
    3 ``episode_progress`` step / episode steps, [0, 1].
Action
    One value ``u`` in [-1, 1] per agent: acceleration ``u · 2 m/s²`` for ``u ≥ 0`` and
    ``u · 3 m/s²`` for ``u < 0`` (:data:`ecorust.control.ACCEL_BOUNDS_MPS2`). The simulation
    applies it as next step's target speed, never above the speed limit, under SUMO's safe-speed
    and red-light checks; when SUMO's lane-change model wants a lane change, it drives the vehicle
    for that step (hierarchical rule).
Reward
    ``r = v − α·1[v < υ] − β·e`` per controlled vehicle and step, with ``v`` the speed (m/s)
    after the step and ``e`` the CO2 (g) of the step from the emission engine (default suite
    ``neuralmoves``, condition 20 °C / 50 %): ``e = rate(v, a, grade) · Δt`` with ``a = (v −
    v_prev)/Δt``, the same numbers :meth:`ecorust.emissions.Suite.score` gives for the
    trajectory row. (α, β, υ) = (35, 3, 1) for π¹ and (10, 3, 1) for π² (DESIGN §4). With
    ``reward_sharing`` every vehicle gets the mean reward of the controlled vehicles on its edge
    (its lane group) at that step.
Residual policies (``residual_on="anticipate"`` or ``"plan"``)
    The agent's action is a correction of a rule (:mod:`ecorust.rl.residual`): of the
    signal-anticipation rule of :mod:`ecorust.rl.teacher` in the normalised action space,
    ``u = clip(u_rule + u_agent, −1, 1)``, or of controller ``plan`` (:mod:`ecorust.control.plan`)
    in acceleration space, ``a = clip(a_plan + action_to_accel(u_agent), a_min, a_max)``.
    A policy that outputs 0 drives exactly like the rule, so PPO starts from a competent driver
    (residual policy learning) instead of from scratch. Exported policies record the rule and
    add it back at inference (:class:`ecorust.rl.policy.Policy`,
    :class:`ecorust.rl.controller.PolicyController`).
Termination and truncation
    A vehicle that left the modeled approaches terminates; at the horizon every remaining agent
    is truncated. Steps with no controlled vehicle on the network are simulated without
    stopping (nothing to decide), so a step never returns an empty agent set mid-episode.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ecorust.control import ACCEL_BOUNDS_MPS2, FEATURES, OBSERVATION_SIZE, Controller
from ecorust.exceptions import ConfigError
from ecorust.rl.residual import action_to_accel

__all__ = [
    "EcoDrivingEnv",
    "RewardWeights",
    "VARIANTS",
    "FEATURE_BOUNDS",
    "CRITIC_FEATURES",
    "action_to_accel",
    "eco_reward",
    "with_alpha",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of ``r = v − alpha·1[v < upsilon] − beta·e`` (e in g, v and upsilon in m/s)."""

    alpha: float
    beta: float
    upsilon_mps: float


#: The study's two policies per partition (DESIGN §4).
VARIANTS: dict[str, RewardWeights] = {"pi1": RewardWeights(35.0, 3.0, 1.0), "pi2": RewardWeights(10.0, 3.0, 1.0)}


def with_alpha(weights: RewardWeights, alpha: float | None) -> RewardWeights:
    """``weights`` with α replaced (``None``: unchanged); raises :class:`ConfigError` if not finite."""
    if alpha is None:
        return weights
    if not np.isfinite(alpha):
        raise ConfigError(f"alpha must be finite, got `{alpha}`")
    return replace(weights, alpha=float(alpha))


#: Critic-only features appended to the actor observation (see the module docstring).
CRITIC_FEATURES = ("edge_density", "edge_mean_speed", "edge_halting_share", "episode_progress")


def _feature_bounds() -> np.ndarray:
    """(low, high) of every observation feature, from :mod:`ecorust.control.observation`'s table."""
    bounds = np.zeros((OBSERVATION_SIZE, 2), dtype=np.float32)
    for index, name in enumerate(FEATURES):
        if name == "speed" or name == "speed_limit" or name.endswith("_speed"):
            bounds[index] = (0.0, 1.5)
        elif name.endswith("_signal"):
            bounds[index] = (-1.0, 1.0)
        elif name == "cycle":
            bounds[index] = (0.0, 2.0)
        else:
            bounds[index] = (0.0, 1.0)
    return bounds


#: ``float32[OBSERVATION_SIZE, 2]``: documented (low, high) of each observation feature.
FEATURE_BOUNDS = _feature_bounds()


def eco_reward(speed_mps: np.ndarray, co2_g: np.ndarray, weights: RewardWeights) -> np.ndarray:
    """The study's per-vehicle reward ``v − α·1[v < υ] − β·e``.

    Examples
    --------
    >>> eco_reward(np.array([0.5, 10.0]), np.array([1.0, 2.0]), VARIANTS["pi1"])
    array([-37.5,   4. ])
    """
    speed_mps = np.asarray(speed_mps, dtype=np.float64)
    return speed_mps - weights.alpha * (speed_mps < weights.upsilon_mps) - weights.beta * np.asarray(co2_g, dtype=np.float64)


class _ExternalController(Controller):
    """Marks the simulation as driven from outside (the environment supplies accelerations)."""

    name = "rl-environment"


def _resolve_partition(partition: int | str) -> int:
    from ecorust import scenarios

    if isinstance(partition, (int, np.integer)):
        scenarios.partition_name(int(partition))  # raises ConfigError when out of range
        return int(partition)
    table = scenarios.partitions()
    match = table.filter(table["name"] == str(partition))
    if match.height:
        return int(match["partition"][0])
    if str(partition).isdigit():
        return _resolve_partition(int(partition))
    raise ConfigError(f"partition `{partition}` is unknown; use an id 0–27 or a name like `{table['name'][21]}`")


class EcoDrivingEnv(ParallelEnv):
    """Eco-driving on one partition's synthetic environments (PettingZoo Parallel API).

    Parameters
    ----------
    partition
        Partition id (0–27) or name (``adoption100-lanes1-phases1``); gives the adoption level
        (penetration) and the lane/phase class of the training grid.
    variant
        ``pi1`` or ``pi2`` (reward weights :data:`VARIANTS`), unless ``weights`` is given.
    weights
        Explicit reward weights.
    environments
        Rows (``environment`` ids of the grid) to sample from; default all 3,840. Held-out
        evaluation passes the complement of the training sample.
    horizon_steps, warmup_steps
        Episode length after the warm-up and the uncontrolled warm-up (steps of 0.5 s).
    suite
        Emission suite name for the reward (default ``neuralmoves``).
    temperature_c, humidity_pct
        Emission condition of the reward.
    reward_sharing
        Give each vehicle the mean reward of the controlled vehicles on its edge.
    residual_on
        ``None`` or a rule spec (``anticipate[:SETTINGS]`` or ``plan[:SETTINGS]``): actions are
        corrections to the rule's (see the module docstring).
    alpha
        Replaces the variant's α (the stop penalty of the reward), e.g. 0 for the variant
        without it (``data/policies/README.md``: under ``neuralmoves`` α pays for crawling).
    record
        Let SUMO write FCD and trip-info outputs (``simulation.finish()`` then returns the
        trajectories). Off by default: training never reads them, and they cost ≈ 30 % of
        SUMO's step time.

    Examples
    --------
    >>> env = EcoDrivingEnv(partition=21, horizon_steps=40)  # doctest: +SKIP
    >>> observations, infos = env.reset(seed=0)              # doctest: +SKIP
    """

    metadata = {"name": "ecorust_eco_driving_v0"}
    critic_feature_dim = len(CRITIC_FEATURES)

    def __init__(
        self,
        partition: int | str = 21,
        variant: str = "pi1",
        *,
        weights: RewardWeights | None = None,
        environments: list[int] | np.ndarray | None = None,
        horizon_steps: int = 1500,
        warmup_steps: int = 50,
        suite: str = "neuralmoves",
        temperature_c: float = 20.0,
        humidity_pct: float = 50.0,
        reward_sharing: bool = False,
        residual_on: str | None = None,
        alpha: float | None = None,
        record: bool = False,
    ):
        from ecorust import scenarios
        from ecorust.rl.residual import residual_base

        self.record = bool(record)
        self.residual_on = residual_on or None
        self._residual = residual_base(self.residual_on)

        if weights is None:
            if variant not in VARIANTS:
                raise ConfigError(f"variant must be one of {sorted(VARIANTS)}, got `{variant}`")
            weights = VARIANTS[variant]
        weights = with_alpha(weights, alpha)
        if horizon_steps < 1 or warmup_steps < 0:
            raise ConfigError(f"need horizon_steps ≥ 1 and warmup_steps ≥ 0, got {horizon_steps}, {warmup_steps}")
        self.partition = _resolve_partition(partition)
        self.partition_name = scenarios.partition_name(self.partition)
        self.variant = variant
        self.weights = weights
        self.grid = scenarios.training_grid(self.partition)
        if environments is not None:
            environments = np.unique(np.asarray(environments, dtype=np.int64))
            if environments.size == 0 or environments.min() < 0 or environments.max() >= self.grid.height:
                raise ConfigError(f"environments must be non-empty ids in 0–{self.grid.height - 1}")
        self.environments = environments
        self.penetration = float(self.grid["penetration"][0])
        self.horizon_steps = int(horizon_steps)
        self.warmup_steps = int(warmup_steps)
        self.suite_name = suite
        self.temperature_c = float(temperature_c)
        self.humidity_pct = float(humidity_pct)
        self.reward_sharing = bool(reward_sharing)
        self.step_length_s = 0.5
        self.possible_agents: list[str] = []
        self.agents: list[str] = []
        self.episode_over = True
        self.environment: int | None = None
        self.simulation = None
        self.simulation_seed: int | None = None
        """Seed of the current episode's simulation (drawn from the environment's generator)."""
        self._suite = None
        self._rng = np.random.default_rng(0)
        self._model_index: dict[str, int] = {}
        self._low = FEATURE_BOUNDS[:, 0].copy()
        self._high = FEATURE_BOUNDS[:, 1].copy()

    # Spaces -------------------------------------------------------------------------------------
    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return spaces.Box(low=self._low, high=self._high, dtype=np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float32)

    # Episode life cycle ---------------------------------------------------------------------------
    def _suite_object(self):
        if self._suite is None:
            from ecorust.emissions import load_suite

            self._suite = load_suite(self.suite_name)
        return self._suite

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None):
        """Start an episode on a sampled (or, with ``options={"environment": id}``, given) grid row."""
        from ecorust.sumo.scenario import training_scenario
        from ecorust.sumo.simulation import Simulation

        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._close_simulation()
        options = dict(options or {})
        if "environment" in options:
            environment = int(options["environment"])
            if not 0 <= environment < self.grid.height:
                raise ConfigError(f"environment must be 0–{self.grid.height - 1}, got `{environment}`")
        elif self.environments is not None:
            environment = int(self._rng.choice(self.environments))
        else:
            environment = int(self._rng.integers(self.grid.height))
        self.environment = environment
        row = self.grid.row(environment, named=True)
        scenario = training_scenario(
            row,
            penetration=self.penetration,
            horizon_steps=self.horizon_steps,
            warmup_steps=self.warmup_steps,
            key=f"{self.partition_name}/env{environment}",
        )
        self.simulation = Simulation(scenario, _ExternalController(), record=self.record)
        self.simulation_seed = int(self._rng.integers(2**31 - 1))
        self.simulation.reset(seed=self.simulation_seed)
        if self._residual is not None:
            self._residual.reset(self.simulation_seed, {"simulation": self.simulation, "scenario": scenario})
        if self.warmup_steps:
            self.simulation.advance(self.warmup_steps)
        self.episode_over = False
        self.possible_agents = []
        self._model_index = {}
        self._steps_taken = 0
        observations = self._observe_until_agents()
        obs_dict = {agent: observations["values"][i] for i, agent in enumerate(self.agents)}
        infos = {agent: {"critic_observation": observations["critic"][i]} for i, agent in enumerate(self.agents)}
        return obs_dict, infos

    def _observe(self) -> dict[str, Any]:
        """Observations of the controlled vehicles now, with critic features and edge codes."""
        simulation = self.simulation
        observed = simulation.observations()
        ids = observed.vehicle_ids
        values = observed.values
        critic = np.zeros((len(ids), len(CRITIC_FEATURES)), dtype=np.float32)
        edge = np.zeros(len(ids), dtype=np.int64)
        if ids:
            state = simulation.step_arrays()
            row_of = {vehicle_id: i for i, vehicle_id in enumerate(state.vehicle_ids)}
            rows = np.fromiter((row_of[v] for v in ids), dtype=np.int64, count=len(ids))
            edges_all = state.lane_key // 16
            unique, inverse, counts = np.unique(edges_all, return_inverse=True, return_counts=True)
            ratio = state.speed_mps / np.maximum(state.speed_limit_mps, 0.1)
            mean_ratio = np.bincount(inverse, weights=ratio, minlength=unique.size) / counts
            halting = np.bincount(inverse, weights=(state.speed_mps < 1.0).astype(np.float64), minlength=unique.size) / counts
            edge = edges_all[rows]
            group = inverse[rows]
            lane_length_m = np.maximum(values[:, FEATURES.index("lane_length")] * 750.0, 10.0)
            lanes = np.maximum(np.rint(values[:, FEATURES.index("lane_count")] * 6.0), 1.0)
            critic[:, 0] = np.clip(counts[group] * 7.5 / (lane_length_m * lanes), 0.0, 1.5)
            critic[:, 1] = np.clip(mean_ratio[group], 0.0, 1.5)
            critic[:, 2] = halting[group]
            for i, vehicle_id in enumerate(ids):
                if vehicle_id not in self._model_index:
                    self._model_index[vehicle_id] = int(
                        self._suite_object().model_index(
                            [observed.vehicle_class[i]], [str(observed.fuel[i])], [observed.model_year[i]]
                        )[0]
                    )
        total = max(self.simulation.total_steps - self.warmup_steps, 1)
        critic[:, 3] = min(max(self.simulation.step_index - self.warmup_steps, 0) / total, 1.0)
        return {"ids": ids, "values": values, "critic": critic, "speed": observed.speed_mps.astype(np.float64), "edge": edge}

    def _observe_until_agents(self, observations: dict[str, Any] | None = None) -> dict[str, Any]:
        """Observe; while nobody is controlled and the horizon is not reached, simulate on."""
        if observations is None:
            observations = self._observe()
        while not observations["ids"] and not self.simulation.done:
            self.simulation.step(None)
            observations = self._observe()
        self._last = observations
        if self.simulation.done:
            # The horizon is reached: vehicles seen now cannot act any more.
            self.agents = []
            self.episode_over = True
        else:
            self.agents = list(observations["ids"])
            known = set(self.possible_agents)
            self.possible_agents.extend(agent for agent in self.agents if agent not in known)
        return observations

    def step(self, actions: Mapping[str, Any]):
        """Apply the agents' normalised accelerations and advance one step (0.5 s)."""
        import libsumo

        if self.simulation is None or self.episode_over:
            raise ConfigError("step() called on a finished episode: call reset() first")
        last = self._last
        acting = list(self.agents)
        u = np.full(len(last["ids"]), np.nan)
        position = {vehicle_id: i for i, vehicle_id in enumerate(last["ids"])}
        for agent, action in actions.items():
            if agent in position:
                u[position[agent]] = np.asarray(action, dtype=np.float64).reshape(-1)[0]
        # Agents without an action (NaN) are left to SUMO for this step.
        if self._residual is not None:
            accel = self._residual.accelerations(last["values"], last["ids"], u)
        else:
            accel = np.where(np.isnan(u), np.nan, action_to_accel(np.nan_to_num(u)))
        self.simulation.step(accel)
        self._steps_taken += 1
        now = self._observe()
        now_index = {vehicle_id: i for i, vehicle_id in enumerate(now["ids"])}

        # Speed after the step of every acting agent (those that left are asked from SUMO).
        dt = self.step_length_s
        m = len(acting)
        v0 = last["speed"][[position[a] for a in acting]] if m else np.zeros(0)
        v1 = np.empty(m)
        edge = np.zeros(m, dtype=np.int64)
        left = np.zeros(m, dtype=bool)
        for i, agent in enumerate(acting):
            j = now_index.get(agent)
            if j is not None:
                v1[i] = now["speed"][j]
                edge[i] = now["edge"][j]
            else:
                left[i] = True
                edge[i] = last["edge"][position[agent]]
                try:
                    v1[i] = libsumo.vehicle.getSpeed(agent)
                except libsumo.TraCIException:
                    v1[i] = v0[i]  # already off the network: its last known speed
        accel_realised = (v1 - v0) / dt
        index = np.array([self._model_index[a] for a in acting], dtype=np.int64)
        co2_g = (
            self._suite_object().rate_g_per_s(v1, accel_realised, np.zeros(m), index, self.temperature_c, self.humidity_pct, threads=1) * dt
            if m
            else np.zeros(0)
        )
        reward = eco_reward(v1, co2_g, self.weights)
        if self.reward_sharing and m:
            groups, inverse = np.unique(edge, return_inverse=True)
            reward = (np.bincount(inverse, weights=reward) / np.bincount(inverse))[inverse]

        done = self.simulation.done
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for i, agent in enumerate(acting):
            j = now_index.get(agent)
            if j is not None:
                observations[agent] = now["values"][j]
                critic = now["critic"][j]
            else:
                observations[agent] = last["values"][position[agent]]
                critic = last["critic"][position[agent]]
            rewards[agent] = float(reward[i])
            terminations[agent] = bool(left[i])
            truncations[agent] = bool(done and not left[i])
            infos[agent] = {"co2_g": float(co2_g[i]), "speed_mps": float(v1[i]), "critic_observation": critic}
        now = self._observe_until_agents(now)
        for i, agent in enumerate(self.agents):
            if agent in observations:
                continue
            observations[agent] = now["values"][i]
            rewards[agent], terminations[agent], truncations[agent] = 0.0, False, False
            infos[agent] = {"critic_observation": now["critic"][i]}
        return observations, rewards, terminations, truncations, infos

    # Clean-up -------------------------------------------------------------------------------------
    def _close_simulation(self) -> None:
        if self.simulation is not None:
            self.simulation.close()
            self.simulation = None

    def close(self) -> None:
        """Stop SUMO and remove its temporary files."""
        self._close_simulation()
