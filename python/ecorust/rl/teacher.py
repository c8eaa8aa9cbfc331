"""A signal-anticipation eco-driving rule, and behaviour cloning of it into a policy (warm start).

:class:`AnticipationController` (controller ``anticipate``) is a hand-written, model-based
eco-driving baseline that reads only the study's observation (:mod:`ecorust.control.observation`):

- On the incoming approach, if the vehicle can reach the stop line before its green ends
  (accelerating at ``a_up`` to the speed limit), it drives on toward the speed limit.
- Otherwise it plans to arrive at the stop line when the next green begins, plus ``lead`` s,
  plus ``headway`` s for every vehicle queued ahead (estimated from the gap to a slow leader,
  7.5 m per queued vehicle), and steers its speed toward ``distance / time-to-arrival`` with a
  time constant ``tau`` (braking at most 3 m/s², accelerating at most ``a_up``). If that speed is
  below ``v_min`` (no room to glide), SUMO's car-following model stops the vehicle (``NaN``).
- In the junction and on the outgoing approach it returns to the speed limit at ``a_up``.

SUMO's safe-speed and red-light checks stay on (``ecorust.sumo.Simulation`` applies every
command under them), so the rule cannot collide or run a red light.

:func:`behaviour_clone` rolls the rule out in the training environments of a partition and fits
the actor's mean to its normalised action and the critic to the rule's discounted returns under
the variant's reward: a warm start for PPO (``ecorust train --teacher anticipate``). Measured
(2026-12-13): 71k samples from about 5 environments cloned into 2×64 networks cut CO2 by −1.8 %
on the held-out environments (the student drifts off the teacher's states), so the shipped
policies use the other route, residual policies on the rule
(:class:`ecorust.rl.env.EcoDrivingEnv` ``residual_on``), which start PPO at the rule itself
(see ``data/policies/README.md``).

The rule's settings were chosen on 20 *training* environments of partition 21 (600-step runs,
seed 0): acceleration ``a_up`` 0.6–2 m/s², ``lead`` 0–4 s, ``headway`` 1.5–2 s, ``v_min`` 2–4 m/s
and ``tau`` 1–2 s all cut CO2 per vehicle by 1.5–2.5 % against ``human``; the defaults below
gave 2.3 % with throughput kept in 19 of 20 environments.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ecorust.control import ACCEL_BOUNDS_MPS2, FEATURES, Controller, parse_settings_spec
from ecorust.exceptions import ConfigError

__all__ = [
    "AnticipationSettings", "AnticipationController", "anticipation_accel", "teacher_actions", "parse_settings", "parse_base",
    "behaviour_clone", "CloneResult", "TEACHERS",
]

logger = logging.getLogger(__name__)

_F = {name: index for index, name in enumerate(FEATURES)}
#: Road length of one queued vehicle (m): SUMO's default car length 5 m + min gap 2.5 m.
QUEUE_SPACING_M = 7.5


@dataclass(frozen=True)
class AnticipationSettings:
    """Settings of the anticipation rule (see the module docstring)."""

    a_up: float = 1.0
    """Acceleration toward the speed limit (m/s²)."""
    tau: float = 2.0
    """Time constant of the speed tracking (s)."""
    headway: float = 2.0
    """Discharge headway per queued vehicle ahead (s)."""
    v_min: float = 2.0
    """Slowest glide speed (m/s); below it the vehicle stops at the line like a human driver."""
    lead: float = 2.0
    """Extra time after the green onset to arrive at the stop line (s)."""

    def validate(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value) or value < 0 or (name in ("a_up", "tau") and value == 0):
                raise ConfigError(f"anticipation setting `{name}` must be finite and {'> 0' if name in ('a_up', 'tau') else '≥ 0'}, got `{value}`")
        if self.a_up > ACCEL_BOUNDS_MPS2[1]:
            raise ConfigError(f"anticipation setting `a_up` must be ≤ {ACCEL_BOUNDS_MPS2[1]} m/s², got `{self.a_up}`")


def anticipation_accel(observations: np.ndarray, settings: AnticipationSettings | None = None) -> np.ndarray:
    """Accelerations (m/s²; ``NaN`` = leave to SUMO) of the anticipation rule for observation rows.

    Examples
    --------
    A lone car 300 m before a red light that turns green in 30 s, at 14 m/s on a 14 m/s road,
    slows down to arrive at the green (300 m / 32 s ≈ 9.4 m/s):

    >>> obs = np.zeros((1, len(FEATURES)), np.float32)
    >>> obs[0, _F["speed"]], obs[0, _F["speed_limit"]] = 1.0, 14 / 30
    >>> obs[0, _F["distance_to_stop"]], obs[0, _F["loc_approaching"]] = 300 / 750, 1.0
    >>> obs[0, _F["signal_red"]], obs[0, _F["time_to_green_1"]] = 1.0, 30 / 120
    >>> obs[0, _F["same_leader_gap"]] = 1.0  # nobody ahead
    >>> anticipation_accel(obs).round(2)
    array([-2.31])
    """
    settings = settings or AnticipationSettings()
    o = np.asarray(observations, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != len(FEATURES):
        raise ConfigError(f"observations must be (n, {len(FEATURES)}), got shape {o.shape}")
    a_up, tau = settings.a_up, settings.tau
    low = ACCEL_BOUNDS_MPS2[0]
    v_lim = o[:, _F["speed_limit"]] * 30.0
    v = o[:, _F["speed"]] * v_lim
    distance = o[:, _F["distance_to_stop"]] * 750.0
    approaching = o[:, _F["loc_approaching"]] > 0.5
    green = o[:, _F["signal_green"]] > 0.5
    time_left = o[:, _F["time_left_in_state"]] * 120.0
    to_green_1 = o[:, _F["time_to_green_1"]] * 120.0
    to_green_2 = o[:, _F["time_to_green_2"]] * 240.0
    gap = o[:, _F["same_leader_gap"]] * 100.0
    leader_speed = o[:, _F["same_leader_speed"]] * v_lim

    # Time to the stop line when accelerating at a_up to the speed limit, then cruising.
    accel_distance = np.maximum(v_lim**2 - v**2, 0.0) / (2.0 * a_up)
    accel_time = np.maximum(v_lim - v, 0.0) / a_up
    reach = np.where(
        distance <= accel_distance,
        (np.sqrt(v**2 + 2.0 * a_up * distance) - v) / a_up,
        accel_time + (distance - accel_distance) / np.maximum(v_lim, 0.1),
    )
    passes = green & (reach < time_left - 0.5)
    next_green = np.where(green, to_green_2, to_green_1)
    # A slow leader within the gap cap (gap < 99 m: present) heads a queue up to the line.
    queued = (leader_speed < 2.0) & (gap < np.minimum(distance, 99.0))
    ahead = np.where(queued, np.maximum(distance - gap, 0.0) / QUEUE_SPACING_M + 1.0, 0.0)
    arrival = next_green + settings.lead + settings.headway * ahead
    glide = np.clip(distance / np.maximum(arrival, 0.1), 0.0, v_lim)
    stop = glide < settings.v_min
    glide_accel = np.clip((glide - v) / tau, low, a_up)
    cruise_accel = np.clip((v_lim - v) / tau, low, a_up)
    accel = np.where(approaching & ~passes, glide_accel, cruise_accel)
    return np.where(approaching & ~passes & stop, np.nan, accel)


def teacher_actions(observations: np.ndarray, settings: AnticipationSettings | None = None) -> np.ndarray:
    """The rule's normalised actions ``u`` in [-1, 1] (the environment's action space).

    Where the rule leaves the vehicle to SUMO (``NaN``), the action is ``u = 1``: the largest
    acceleration command, which SUMO's safe speed (the IDM stopping behaviour) caps, so the
    vehicle stops at the line as it would under its own model.
    """
    accel = anticipation_accel(observations, settings)
    low, high = ACCEL_BOUNDS_MPS2
    u = np.where(accel >= 0.0, accel / high, accel / -low)
    return np.clip(np.where(np.isnan(u), 1.0, u), -1.0, 1.0)


class AnticipationController(Controller):
    """Controller ``anticipate[:a_up=1,tau=2,...]``: the signal-anticipation rule."""

    name = "anticipate"

    def __init__(self, settings: AnticipationSettings | None = None):
        self.settings = settings or AnticipationSettings()
        self.settings.validate()

    def act(self, observations: np.ndarray, vehicle_ids: Sequence[str]) -> np.ndarray:
        if len(observations) == 0:
            return np.zeros(0)
        return anticipation_accel(observations, self.settings)


def parse_settings(argument: str | None) -> AnticipationSettings:
    """``"a_up=1.2,lead=3"`` → settings (unknown names or non-numbers raise :class:`ConfigError`)."""
    values = parse_settings_spec("anticipate", argument, AnticipationSettings.__dataclass_fields__)
    settings = AnticipationSettings(**values)
    settings.validate()
    return settings


def parse_base(spec: str) -> Callable[[np.ndarray], np.ndarray]:
    """The normalised-action function of a rule spec (``anticipate`` or ``anticipate:SETTINGS``).

    Used by residual policies (:class:`ecorust.rl.env.EcoDrivingEnv` ``residual_on``,
    :class:`ecorust.rl.policy.Policy`).
    """
    name, _, argument = str(spec).partition(":")
    if name != "anticipate":
        raise ConfigError(f"unknown rule `{spec}` for a residual policy; known: anticipate[:SETTINGS]")
    settings = parse_settings(argument or None)
    return lambda observations: teacher_actions(observations, settings)


#: Teachers for :func:`behaviour_clone` (``ecorust train --teacher NAME``).
TEACHERS: dict[str, Callable[[np.ndarray], np.ndarray]] = {"anticipate": teacher_actions}


@dataclass
class CloneResult:
    """What :func:`behaviour_clone` produced."""

    checkpoint: Path
    samples: int
    actor_mse: float
    critic_mse: float
    teacher_return_per_vehicle: float
    teacher_co2_g_per_vehicle: float
    wall_s: float
    target_variance: float = math.nan
    """Variance of the teacher's actions in the data: the MSE of the best constant predictor."""


def behaviour_clone(
    make_env: Callable[[int], Any],
    config: Any,
    output: str | Path,
    *,
    teacher: str = "anticipate",
    steps: int = 2000,
    epochs: int = 30,
    learning_rate: float = 1e-3,
    batch_size: int = 512,
    seed: int = 0,
    progress: Callable[[str, int, int], None] | None = None,
) -> CloneResult:
    """Fit a fresh actor-critic to a teacher's driving (a PPO warm start).

    Parameters
    ----------
    make_env
        ``make_env(seed) -> AgentVectorEnv`` (as for :func:`ecorust.rl.ppo.train`).
    config
        :class:`~ecorust.rl.ppo.PPOConfig`: network shape, discount, reward scale, initial
        log-std (kept: the actor's exploration noise starts where PPO would start it).
    output
        Folder; the networks are written to ``output/teacher.pt`` (the ``init_from`` format).
    teacher
        Key of :data:`TEACHERS`.
    steps
        Vector steps of teacher rollouts (every agent of every environment is one sample per step).
    epochs, learning_rate, batch_size
        Supervised fit: mean squared error of the actor's mean against the teacher's action,
        and of the critic against the discounted return of the teacher's rollout (the last
        ``min(steps // 4, 200)`` steps are used for the actor only: their returns are cut off).
    seed
        Seeds the environments, the network initialisation and the minibatch order.
    progress
        ``progress(stage, done, total)`` with stage ``rollout`` or ``fit``.
    """
    import time

    import torch

    from ecorust.rl.ppo import ActorCritic, compute_gae, seed_everything

    if teacher not in TEACHERS:
        raise ConfigError(f"unknown teacher `{teacher}`; known: {', '.join(sorted(TEACHERS))}")
    if steps < 8 or epochs < 1 or batch_size < 1 or not learning_rate > 0:
        raise ConfigError(f"behaviour cloning needs steps ≥ 8, epochs ≥ 1, batch_size ≥ 1 and learning_rate > 0 (got {steps}, {epochs}, {batch_size}, {learning_rate})")
    act = TEACHERS[teacher]
    start = time.perf_counter()
    seed_everything(seed)
    torch.set_num_threads(config.torch_threads)
    envs = make_env(int(np.random.SeedSequence([seed, 7]).generate_state(1)[0] & 0x7FFFFFFF))
    records: list[dict[str, np.ndarray]] = []
    episodes = []
    try:
        batch = envs.reset()
        obs_dim, state_dim = envs.obs_dim, envs.state_dim
        for step in range(steps):
            u = act(batch.obs).astype(np.float32)
            result = envs.step(u)
            done = result.terminated | result.truncated
            records.append(
                {
                    "keys": batch.keys, "obs": batch.obs, "state": batch.state, "u": u,
                    "reward": result.reward.astype(np.float64) * config.reward_scale,
                    "value": np.zeros(len(u)), "next_value": np.zeros(len(u)), "done": done,
                }
            )
            episodes.extend(result.episodes)
            batch = result.batch
            if progress is not None:
                progress("rollout", step + 1, steps)
    finally:
        envs.close()
    # Discounted returns of the teacher (lambda = 1 with zero values: Monte-Carlo returns).
    _, returns = compute_gae(records, config.gamma, 1.0)
    obs = np.concatenate([r["obs"] for r in records]).astype(np.float32)
    state = np.concatenate([r["state"] for r in records]).astype(np.float32)
    target_u = np.concatenate([r["u"] for r in records]).astype(np.float32)
    sizes = np.array([len(r["u"]) for r in records])
    cut = int(sizes[: len(records) - min(steps // 4, 200)].sum())
    critic_rows = np.arange(cut)

    model = ActorCritic(obs_dim, state_dim, config)
    optimizer = torch.optim.Adam(model.parameters(), lr=learning_rate)
    obs_t, state_t = torch.from_numpy(obs), torch.from_numpy(state)
    u_t = torch.from_numpy(target_u).unsqueeze(-1)
    ret_t = torch.from_numpy(returns.astype(np.float32))
    generator = torch.Generator().manual_seed(seed)
    n = len(obs)
    actor_mse = critic_mse = math.nan
    for epoch in range(epochs):
        order = torch.randperm(n, generator=generator)
        for begin in range(0, n, batch_size):
            rows = order[begin : begin + batch_size]
            actor_loss = ((model.actor(obs_t[rows]) - u_t[rows]) ** 2).mean()
            critic_pick = rows[rows < cut]
            loss = actor_loss
            if len(critic_pick):
                loss = loss + 0.5 * ((model.value(state_t[critic_pick]) - ret_t[critic_pick]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.max_grad_norm * 10)
            optimizer.step()
        with torch.no_grad():
            actor_mse = float(((model.actor(obs_t) - u_t) ** 2).mean())
            critic_mse = float(((model.value(state_t[critic_rows]) - ret_t[critic_rows]) ** 2).mean()) if cut else math.nan
        logger.info("behaviour cloning epoch %d/%d: actor MSE %.4f, critic MSE %.4f", epoch + 1, epochs, actor_mse, critic_mse)
        if progress is not None:
            progress("fit", epoch + 1, epochs)
    with torch.no_grad():
        model.log_std.fill_(float(config.initial_log_std))
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    checkpoint = output / "teacher.pt"
    torch.save({"model": model.state_dict(), "teacher": teacher, "samples": n, "actor_mse": actor_mse, "critic_mse": critic_mse}, checkpoint)

    def _mean(values: list[float]) -> float:
        finite = [v for v in values if v == v]
        return float(np.mean(finite)) if finite else math.nan

    return CloneResult(
        checkpoint, n, actor_mse, critic_mse,
        _mean([e.return_per_vehicle for e in episodes]), _mean([e.co2_g_per_vehicle for e in episodes]),
        time.perf_counter() - start, float(np.var(target_u)),
    )
