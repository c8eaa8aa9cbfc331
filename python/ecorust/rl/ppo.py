"""Multi-task PPO for eco-driving, in one module (CleanRL manner), read top to bottom.

One policy is shared by every controlled vehicle of every environment (parameter sharing). The
actor sees the vehicle's own observation; the critic sees it plus context of the whole approach
(centralised training, decentralised execution). Agents appear and leave, so a rollout is a list
of steps with a varying number of agents; each agent's transitions are chained by its key for
GAE (:func:`compute_gae`). Losses: clipped surrogate, clipped value loss, adaptive KL penalty
(RLlib's rule), entropy bonus. Defaults are the study's (DESIGN §4).

Checkpoints (every ``checkpoint_every`` updates, atomically replaced) hold the networks, the
optimizer, the KL coefficient, the counters and every random generator; ``resume=True`` continues
the same run: same update counter, the CSV log appended without duplicates. Environment episodes
are not checkpointed (a SUMO simulation cannot be), so a resumed run restarts its episodes.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import random
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ecorust.exceptions import ConfigError

__all__ = ["PPOConfig", "ActorCritic", "compute_gae", "train", "warm_start", "TrainResult", "LOG_COLUMNS"]

logger = logging.getLogger(__name__)

LOG_COLUMNS = [
    "update",
    "agent_steps",
    "env_steps",
    "wall_s",
    "episodes",
    "return_per_vehicle",
    "co2_g_per_vehicle",
    "throughput_veh_per_h",
    "env_steps_per_s",
    "samples_per_s",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "kl_coef",
    "clip_fraction",
    "explained_variance",
]


@dataclass
class PPOConfig:
    """PPO hyperparameters (defaults from the study, DESIGN §4, unless marked ours)."""

    updates: int = 200
    """Number of PPO updates (rollout + optimisation rounds) of the run."""
    rollout_steps: int = 256
    """Vector steps per rollout (ours); every environment advances this many steps per update."""
    gamma: float = 0.99
    """Discount factor per step."""
    gae_lambda: float = 0.95
    """GAE lambda (ours; the study does not state it)."""
    clip_coef: float = 0.03
    """Clip range of the probability ratio in the surrogate loss."""
    value_clip: float = 3.0
    """Clip range of the value change from the rollout's value (in scaled-return units)."""
    value_coef: float = 1.0
    """Weight of the value loss."""
    kl_coef: float = 0.1
    """Initial KL penalty coefficient (adapted after every update)."""
    kl_target: float = 0.02
    """KL target: the coefficient grows ×1.5 above 2× target and halves below ½× target."""
    entropy_coef: float = 0.005
    """Weight of the entropy bonus."""
    epochs: int = 10
    """Gradient passes over each rollout (``num_sgd_iter``)."""
    minibatches: int = 1
    """Minibatches per pass (ours); 1 means one full-batch gradient step per pass."""
    learning_rate: float = 1e-4
    """Adam learning rate."""
    adam_betas: tuple[float, float] = (0.9, 0.999)
    """Adam betas."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip (ours)."""
    hidden_layers: int = 4
    """Hidden layers of the actor and of the critic."""
    hidden_size: int = 256
    """Units per hidden layer (tanh)."""
    initial_log_std: float = -0.5
    """Initial log standard deviation of the Gaussian action distribution (ours)."""
    initial_action_mean: float = 0.0
    """Initial bias of the actor's output (ours). In the SUMO environment a positive value
    (gentle acceleration, capped at the speed limit, with SUMO's red-light braking) starts the
    policy near a greedy human driver instead of one that never pulls away from a stop."""
    reward_scale: float = 0.01
    """Rewards are multiplied by this before GAE (ours): keeps returns of order 1 for the critic."""
    normalize_advantages: bool = True
    """Normalise advantages per minibatch (ours)."""
    seed: int = 0
    """Seed of random, numpy, torch and the environments' episode seeds."""
    checkpoint_every: int = 10
    """Write a checkpoint every this many updates (and after the last)."""
    critic_warmup_updates: int = 0
    """The first this many updates train only the critic (ours): the actor — a warm start such
    as a residual policy on a rule — does not move while the value function is still random,
    and the KL coefficient is not adapted. 0 = off."""
    torch_threads: int = 1
    """torch intra-op threads in the learner process."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` for values outside their allowed range."""
        positive = ["updates", "rollout_steps", "epochs", "minibatches", "hidden_layers", "hidden_size", "checkpoint_every"]
        for name in positive:
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"PPO `{name}` must be ≥ 1, got `{getattr(self, name)}`")
        if int(self.critic_warmup_updates) < 0:
            raise ConfigError(f"PPO `critic_warmup_updates` must be ≥ 0, got `{self.critic_warmup_updates}`")
        for name in ["gamma", "gae_lambda"]:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"PPO `{name}` must be in [0, 1], got `{getattr(self, name)}`")
        for name in ["clip_coef", "value_clip", "learning_rate", "kl_target", "reward_scale"]:
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"PPO `{name}` must be > 0, got `{getattr(self, name)}`")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary of every field."""
        values = asdict(self)
        values["adam_betas"] = list(self.adam_betas)
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PPOConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`ConfigError`."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ConfigError(f"unknown PPO fields {sorted(unknown)}; allowed: {sorted(known)}")
        values = dict(values)
        if "adam_betas" in values:
            values["adam_betas"] = tuple(values["adam_betas"])
        return cls(**values)


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's global generators."""
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _mlp(input_dim: int, hidden_layers: int, hidden_size: int, output_dim: int, output_gain: float):
    import torch.nn as nn

    layers: list[nn.Module] = []
    width = input_dim
    for _ in range(hidden_layers):
        linear = nn.Linear(width, hidden_size)
        nn.init.orthogonal_(linear.weight, gain=math.sqrt(2.0))
        nn.init.zeros_(linear.bias)
        layers += [linear, nn.Tanh()]
        width = hidden_size
    head = nn.Linear(width, output_dim)
    nn.init.orthogonal_(head.weight, gain=output_gain)
    nn.init.zeros_(head.bias)
    layers.append(head)
    return nn.Sequential(*layers)


def _actor_critic_class():
    import torch
    import torch.nn as nn

    class _ActorCritic(nn.Module):
        """Separate actor (Gaussian mean, state-free log-std) and critic MLPs with tanh units."""

        def __init__(self, obs_dim: int, state_dim: int, config: PPOConfig, action_dim: int = 1):
            super().__init__()
            self.obs_dim, self.state_dim, self.action_dim = obs_dim, state_dim, action_dim
            # Gains 0.01 (actor head) and 1 (critic head) as in CleanRL: a near-uniform start.
            self.actor = _mlp(obs_dim, config.hidden_layers, config.hidden_size, action_dim, 0.01)
            self.critic = _mlp(state_dim, config.hidden_layers, config.hidden_size, 1, 1.0)
            self.log_std = nn.Parameter(torch.full((action_dim,), float(config.initial_log_std)))
            with torch.no_grad():
                self.actor[-1].bias.fill_(float(config.initial_action_mean))

        def value(self, state: torch.Tensor) -> torch.Tensor:
            return self.critic(state).squeeze(-1)

        def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
            mean = self.actor(obs)
            return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))

    return _ActorCritic


def ActorCritic(obs_dim: int, state_dim: int, config: PPOConfig, action_dim: int = 1):  # noqa: N802
    """Build the actor-critic module (a factory, so torch is imported only when used)."""
    return _actor_critic_class()(obs_dim, state_dim, config, action_dim)


def compute_gae(
    steps: list[dict[str, np.ndarray]],
    gamma: float,
    gae_lambda: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation over a rollout with agents that appear and leave.

    Parameters
    ----------
    steps
        One dictionary per vector step with arrays over that step's agents: ``keys`` (int64),
        ``reward``, ``value`` (V(s_t)), ``next_value`` (V(s_{t+1}), already 0 where the agent
        terminated), ``done`` (terminated or truncated: the chain stops).
    gamma, gae_lambda
        Discount and GAE lambda.

    Returns
    -------
    advantages, returns
        Flat arrays in step-major order (the order of ``np.concatenate`` over ``steps``).

    Notes
    -----
    ``A_t = δ_t + γλ(1 − done_t) A_{t+1}`` with ``δ_t = r_t + γ V(s_{t+1}) − V(s_t)``, where
    ``A_{t+1}`` is the same agent's advantage at the next step, or 0 when the rollout ends there
    (a truncated chain is bootstrapped by ``V(s_{t+1})`` in ``δ_t``).

    Examples
    --------
    >>> step = {"keys": np.array([1]), "reward": np.array([1.0]), "value": np.array([0.0]),
    ...         "next_value": np.array([0.0]), "done": np.array([True])}
    >>> compute_gae([step], 0.99, 0.95)[0]
    array([1.])
    """
    advantages = [np.zeros(0)] * len(steps)
    next_keys = np.zeros(0, dtype=np.int64)
    next_adv = np.zeros(0)
    for t in range(len(steps) - 1, -1, -1):
        step = steps[t]
        delta = step["reward"] + gamma * step["next_value"] - step["value"]
        following = np.zeros_like(delta)
        if next_keys.size:
            order = np.argsort(next_keys)
            sorted_keys = next_keys[order]
            position = np.clip(np.searchsorted(sorted_keys, step["keys"]), 0, sorted_keys.size - 1)
            found = sorted_keys[position] == step["keys"]
            following[found] = next_adv[order[position[found]]]
        adv = delta + gamma * gae_lambda * (1.0 - step["done"].astype(np.float64)) * following
        advantages[t] = adv
        next_keys, next_adv = step["keys"], adv
    flat_adv = np.concatenate(advantages) if steps else np.zeros(0)
    flat_values = np.concatenate([s["value"] for s in steps]) if steps else np.zeros(0)
    return flat_adv, flat_adv + flat_values


@dataclass
class TrainResult:
    """Outcome of :func:`train`."""

    model: Any
    updates_done: int
    agent_steps: int
    env_steps: int
    wall_s: float
    log_path: Path
    history: list[dict[str, float]] = field(default_factory=list)


def _numpy_rng_state() -> dict[str, Any]:
    """numpy's global RNG state in a form ``torch.load(weights_only=True)`` accepts."""
    import torch

    name, keys, position, has_gauss, cached = np.random.get_state()
    return {"name": str(name), "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)), "position": int(position),
            "has_gauss": int(has_gauss), "cached": float(cached)}


def _set_numpy_rng_state(state: dict[str, Any]) -> None:
    np.random.set_state((state["name"], state["keys"].numpy().astype(np.uint32), state["position"], state["has_gauss"], state["cached"]))


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read an ecorust checkpoint with ``torch.load(weights_only=True)``: tensors and plain data only.

    Raises
    ------
    ModelError
        The file holds anything else (a pickle that would run code or build arbitrary objects is
        refused, never executed) or is not a torch file.
    """
    import pickle

    import torch

    from ecorust.exceptions import ModelError

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, AttributeError, TypeError) as error:
        raise ModelError(f"`{path}` is not a weights-only ecorust checkpoint (refused; nothing in it was executed): {error}") from error


def warm_start(model: Any, init_from: str | os.PathLike[str]) -> str:
    """Load the networks that start a run (a warm start) into ``model``; returns what was loaded.

    ``init_from`` is either a run's ``checkpoint.pt`` (actor and critic are loaded) or an exported policy
    (a folder with ``policy.safetensors`` + ``policy.json``, or either file): then only the actor and its
    log-std are loaded and the critic keeps its fresh initialisation — which is what a critic warm-up
    (``PPOConfig.critic_warmup_updates``) is for, so a shipped policy can be fine-tuned without its run folder.
    Raises :class:`ConfigError` when the path holds neither, or the networks' shapes differ.
    """
    import torch

    path = Path(init_from)
    if path.is_file() and path.suffix not in (".json", ".safetensors"):
        model.load_state_dict(load_checkpoint(path)["model"])
        return "checkpoint"
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    from ecorust.rl.policy import _paths

    weights_path, metadata_path = _paths(path)
    if not weights_path.is_file():
        raise ConfigError(f"cannot warm-start from `{init_from}`: neither a checkpoint (`checkpoint.pt`) nor a "
                          f"policy folder (no `{weights_path}`)")
    try:
        tensors = load_file(str(weights_path))
    except (SafetensorError, OSError) as error:
        raise ConfigError(f"cannot warm-start: cannot read policy weights `{weights_path}`: {error}") from error
    linear = [m for m in model.actor if isinstance(m, torch.nn.Linear)]
    expected = {f"actor.{i}.{kind}": tuple(getattr(layer, kind).shape) for i, layer in enumerate(linear)
                for kind in ("weight", "bias")}
    expected["log_std"] = tuple(model.log_std.shape)
    got = {name: tuple(array.shape) for name, array in tensors.items()}
    if got != expected:
        raise ConfigError(f"cannot warm-start from `{weights_path}`: its actor {sorted(got.items())} differs from "
                          f"this run's {sorted(expected.items())} (observation size or network width)")
    with torch.no_grad():
        for i, layer in enumerate(linear):
            layer.weight.copy_(torch.from_numpy(tensors[f"actor.{i}.weight"]))
            layer.bias.copy_(torch.from_numpy(tensors[f"actor.{i}.bias"]))
        model.log_std.copy_(torch.from_numpy(tensors["log_std"]))
    return "policy"


def _save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    import torch

    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def train(
    make_env: Callable[[int], Any],
    config: PPOConfig,
    output: str | os.PathLike[str],
    resume: bool = False,
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
    metadata: dict[str, Any] | None = None,
    init_from: str | os.PathLike[str] | None = None,
) -> TrainResult:
    """Train one shared policy with PPO.

    Parameters
    ----------
    make_env
        ``make_env(seed) -> AgentVectorEnv`` (the vectorised wrapper of :mod:`ecorust.rl.vector`),
        called once at the start (and again on resume, with a seed derived from the update).
    config
        Hyperparameters.
    output
        Run folder: ``checkpoint.pt``, ``log.csv``, ``config.json``.
    resume
        Continue from ``output/checkpoint.pt`` (raises :class:`ConfigError` when it is missing).
    progress
        Called after every update with ``(update, total, row)``; the CLI draws its bar with it.
    metadata
        Extra JSON-ready information stored in ``config.json`` and the checkpoint.
    init_from
        A checkpoint of another run whose networks (not optimizer, not counters) start this one, or an
        exported policy whose actor does (the critic starts fresh): see :func:`warm_start`. Ignored when
        resuming.

    Returns
    -------
    TrainResult
    """
    import torch

    config.validate()
    torch.set_num_threads(config.torch_threads)
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    checkpoint_path = output / "checkpoint.pt"
    log_path = output / "log.csv"

    start_update, agent_steps, env_steps, wall_offset = 0, 0, 0, 0.0
    seed_everything(config.seed)
    state = None
    if resume:
        if not checkpoint_path.is_file():
            raise ConfigError(f"cannot resume: no checkpoint at `{checkpoint_path}`")
        # Tensors and plain data only (RNG states are stored in that form): weights_only=True.
        state = load_checkpoint(checkpoint_path)
        saved = PPOConfig.from_dict(state["config"])
        if (saved.hidden_layers, saved.hidden_size) != (config.hidden_layers, config.hidden_size):
            raise ConfigError(
                f"cannot resume `{checkpoint_path}`: network {saved.hidden_layers}×{saved.hidden_size} "
                f"differs from the requested {config.hidden_layers}×{config.hidden_size}"
            )
        start_update = int(state["update"])
        agent_steps, env_steps, wall_offset = int(state["agent_steps"]), int(state["env_steps"]), float(state["wall_s"])

    # Environments get a seed that differs per (re)start so a resumed run does not replay episodes.
    envs = make_env(int(np.random.SeedSequence([config.seed, start_update]).generate_state(1)[0] & 0x7FFFFFFF))
    try:
        model = ActorCritic(envs.obs_dim, envs.state_dim, config)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate, betas=config.adam_betas, eps=1e-5)
        kl_coef = config.kl_coef
        if init_from is not None and state is None:
            warm_start(model, init_from)
        if state is not None:
            model.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
            for group in optimizer.param_groups:  # a resumed run may change the learning rate
                group["lr"] = config.learning_rate
            kl_coef = float(state["kl_coef"])
            random.setstate(state["python_rng"])
            _set_numpy_rng_state(state["numpy_rng"])
            torch.set_rng_state(state["torch_rng"])
        (output / "config.json").write_text(
            json.dumps({"ppo": config.to_dict(), "obs_dim": envs.obs_dim, "state_dim": envs.state_dim, **(metadata or {})}, indent=2)
        )
        history = _read_log(log_path, upto=start_update) if resume else []
        _write_log(log_path, history)

        batch = envs.reset()
        wall_start = time.perf_counter()
        update = start_update
        for update in range(start_update + 1, config.updates + 1):
            # ---- Rollout -------------------------------------------------------------------
            rollout_start = time.perf_counter()
            steps: list[dict[str, np.ndarray]] = []
            episodes = []
            for _ in range(config.rollout_steps):
                with torch.no_grad():
                    obs_t = torch.from_numpy(batch.obs)
                    dist = model.distribution(obs_t)
                    action = dist.sample()
                    logprob = dist.log_prob(action).sum(-1)
                    value = model.value(torch.from_numpy(batch.state))
                result = envs.step(action.numpy()[:, 0])
                with torch.no_grad():
                    next_value = model.value(torch.from_numpy(result.next_state)).numpy().astype(np.float64)
                next_value[result.terminated] = 0.0
                steps.append(
                    {
                        "keys": batch.keys,
                        "obs": batch.obs,
                        "state": batch.state,
                        "action": action.numpy(),
                        "logprob": logprob.numpy(),
                        "mean": dist.mean.numpy(),
                        "value": value.numpy().astype(np.float64),
                        "next_value": next_value,
                        "reward": result.reward.astype(np.float64) * config.reward_scale,
                        "done": result.terminated | result.truncated,
                    }
                )
                episodes.extend(result.episodes)
                batch = result.batch
            rollout_s = time.perf_counter() - rollout_start
            advantages, returns = compute_gae(steps, config.gamma, config.gae_lambda)
            n_samples = advantages.shape[0]
            agent_steps += n_samples
            env_steps += config.rollout_steps * envs.num_envs

            # ---- Optimisation -----------------------------------------------------------------
            critic_only = update <= config.critic_warmup_updates
            stats = _optimise(model, optimizer, steps, advantages, returns, config, kl_coef, critic_only=critic_only)
            # Adaptive KL coefficient (RLlib's rule).
            if critic_only:
                pass
            elif stats["approx_kl"] > 2.0 * config.kl_target:
                kl_coef *= 1.5
            elif stats["approx_kl"] < 0.5 * config.kl_target:
                kl_coef *= 0.5
            wall_s = wall_offset + time.perf_counter() - wall_start
            row = {
                "update": update,
                "agent_steps": agent_steps,
                "env_steps": env_steps,
                "wall_s": round(wall_s, 3),
                "episodes": len(episodes),
                "return_per_vehicle": _nanmean([e.return_per_vehicle for e in episodes]),
                "co2_g_per_vehicle": _nanmean([e.co2_g_per_vehicle for e in episodes]),
                "throughput_veh_per_h": _nanmean([e.throughput_veh_per_h for e in episodes]),
                "env_steps_per_s": config.rollout_steps * envs.num_envs / max(rollout_s, 1e-9),
                "samples_per_s": n_samples / max(time.perf_counter() - rollout_start, 1e-9),
                "kl_coef": kl_coef,
                **stats,
            }
            history.append(row)
            _append_log(log_path, row)
            if progress is not None:
                progress(update, config.updates, row)
            if update % config.checkpoint_every == 0 or update == config.updates:
                _save_checkpoint(
                    checkpoint_path,
                    {
                        "model": model.state_dict(),
                        "optimizer": optimizer.state_dict(),
                        "kl_coef": kl_coef,
                        "update": update,
                        "agent_steps": agent_steps,
                        "env_steps": env_steps,
                        "wall_s": wall_s,
                        "config": config.to_dict(),
                        "obs_dim": envs.obs_dim,
                        "state_dim": envs.state_dim,
                        "metadata": metadata or {},
                        "python_rng": random.getstate(),
                        "numpy_rng": _numpy_rng_state(),
                        "torch_rng": torch.get_rng_state(),
                    },
                )
        wall_total = wall_offset + time.perf_counter() - wall_start
    finally:
        envs.close()
    return TrainResult(model, max(update, start_update), agent_steps, env_steps, wall_total, log_path, history)


def _optimise(model, optimizer, steps, advantages, returns, config: PPOConfig, kl_coef: float, critic_only: bool = False) -> dict[str, float]:
    """``config.epochs`` passes of clipped PPO with KL penalty over the rollout (``critic_only``: the value loss alone)."""
    import torch

    obs = torch.from_numpy(np.concatenate([s["obs"] for s in steps]))
    state = torch.from_numpy(np.concatenate([s["state"] for s in steps]))
    actions = torch.from_numpy(np.concatenate([s["action"] for s in steps]))
    old_logprob = torch.from_numpy(np.concatenate([s["logprob"] for s in steps]))
    old_mean = torch.from_numpy(np.concatenate([s["mean"] for s in steps]))
    old_value = torch.from_numpy(np.concatenate([s["value"] for s in steps]).astype(np.float32))
    adv_all = torch.from_numpy(advantages.astype(np.float32))
    ret_all = torch.from_numpy(returns.astype(np.float32))
    old_std = model.log_std.detach().exp().expand_as(old_mean).clone()
    n = obs.shape[0]
    minibatch = max(1, math.ceil(n / config.minibatches))
    totals = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0, "clip_fraction": 0.0}
    count = 0
    for _ in range(config.epochs):
        permutation = torch.randperm(n)
        for begin in range(0, n, minibatch):
            index = permutation[begin : begin + minibatch]
            dist = model.distribution(obs[index])
            logprob = dist.log_prob(actions[index]).sum(-1)
            ratio = (logprob - old_logprob[index]).exp()
            adv = adv_all[index]
            if config.normalize_advantages and adv.numel() > 1:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            policy_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - config.clip_coef, 1 + config.clip_coef)).mean()
            old_dist = torch.distributions.Normal(old_mean[index], old_std[index])
            kl = torch.distributions.kl_divergence(old_dist, dist).sum(-1).mean()
            value = model.value(state[index])
            value_clipped = old_value[index] + (value - old_value[index]).clamp(-config.value_clip, config.value_clip)
            value_loss = 0.5 * torch.max((value - ret_all[index]) ** 2, (value_clipped - ret_all[index]) ** 2).mean()
            entropy = dist.entropy().sum(-1).mean()
            if critic_only:
                loss = config.value_coef * value_loss
            else:
                loss = policy_loss + kl_coef * kl - config.entropy_coef * entropy + config.value_coef * value_loss
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.max_grad_norm)
            optimizer.step()
            totals["policy_loss"] += policy_loss.item()
            totals["value_loss"] += value_loss.item()
            totals["entropy"] += entropy.item()
            totals["approx_kl"] += kl.item()
            totals["clip_fraction"] += ((ratio - 1).abs() > config.clip_coef).float().mean().item()
            count += 1
    stats = {name: value / max(count, 1) for name, value in totals.items()}
    with torch.no_grad():
        predicted = model.value(state).numpy()
    variance = float(np.var(returns))
    stats["explained_variance"] = float("nan") if variance == 0 else 1.0 - float(np.var(returns - predicted)) / variance
    return stats


def _nanmean(values: list[float]) -> float:
    finite = [v for v in values if v == v]
    return float(np.mean(finite)) if finite else float("nan")


def _write_log(path: Path, rows: list[dict[str, float]]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=LOG_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k) for k in LOG_COLUMNS})
    os.replace(tmp, path)


def _append_log(path: Path, row: dict[str, float]) -> None:
    with path.open("a", newline="") as handle:
        csv.DictWriter(handle, fieldnames=LOG_COLUMNS).writerow({k: row.get(k) for k in LOG_COLUMNS})


_INTEGER_COLUMNS = {"update", "agent_steps", "env_steps", "episodes"}


def _read_log(path: Path, upto: int) -> list[dict[str, float]]:
    """Rows of an existing log up to update ``upto`` (later rows belong to lost work)."""
    if not path.is_file():
        return []
    with path.open(newline="") as handle:
        rows = [
            {k: (int(float(v)) if k in _INTEGER_COLUMNS else float(v)) if v not in ("", None) else float("nan") for k, v in r.items()}
            for r in csv.DictReader(handle)
        ]
    return [r for r in rows if r["update"] <= upto]
