"""Training one partition's policy: environments, PPO run, export (the library behind ``ecorust train``).

Held-out split: for every partition the grid rows are shuffled with
:data:`HELD_OUT_SEED`; the first :data:`HELD_OUT_COUNT` (20) are held out for evaluation and
never sampled in training (:func:`split_environments`). The same ids are held out in every
partition (the grids have the same layout), so results compare across adoption levels.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ecorust.exceptions import ConfigError
from ecorust.rl.ppo import PPOConfig, TrainResult, train

__all__ = [
    "HELD_OUT_SEED",
    "HELD_OUT_COUNT",
    "partition_names",
    "split_environments",
    "make_vector_env",
    "export_checkpoint",
    "train_policy",
    "TrainingSummary",
    "estimate_compute",
    "ComputeEstimate",
]

logger = logging.getLogger(__name__)

#: PPO settings of the SUMO environment that differ from :class:`PPOConfig`'s defaults (ours):
#: start near a greedy driver (u = 0.5 → 1 m/s² until the speed limit; SUMO brakes for red
#: lights) with less action noise, so early episodes do not stall in self-made jams.
SUMO_PPO_DEFAULTS: dict[str, Any] = {"initial_action_mean": 0.5, "initial_log_std": -1.0}

HELD_OUT_SEED = 20_261_213
HELD_OUT_COUNT = 20
GRID_SIZE = 3840


def partition_names() -> list[str]:
    """The 28 partition names in id order."""
    from ecorust import scenarios

    return list(scenarios.partitions()["name"])


def split_environments(grid_size: int = GRID_SIZE, held_out: int = HELD_OUT_COUNT) -> tuple[np.ndarray, np.ndarray]:
    """``(training ids, held-out ids)`` of a training grid (see the module docstring).

    Examples
    --------
    >>> train_ids, held_out_ids = split_environments()
    >>> len(train_ids), len(held_out_ids), bool(np.intersect1d(train_ids, held_out_ids).size)
    (3820, 20, False)
    """
    order = np.random.default_rng(HELD_OUT_SEED).permutation(grid_size)
    return np.sort(order[held_out:]), np.sort(order[:held_out])


def _make_env_for_worker(partition: str, variant: str, environments: np.ndarray, options: dict[str, Any]):
    from ecorust.rl.env import EcoDrivingEnv

    return EcoDrivingEnv(partition, variant, environments=environments, **options)


def make_vector_env(
    partition: str | int,
    variant: str,
    workers: int,
    env_options: dict[str, Any] | None = None,
    environments: np.ndarray | None = None,
) -> Callable[[int], Any]:
    """``make_env(seed) -> AgentVectorEnv`` over ``workers`` SUMO environments (one process each)."""
    from ecorust.rl.vector import AgentVectorEnv

    if workers < 1:
        raise ConfigError(f"--workers must be ≥ 1, got `{workers}`")
    if environments is None:
        environments = split_environments()[0]
    factory = partial(_make_env_for_worker, str(partition), variant, np.asarray(environments), dict(env_options or {}))
    return lambda seed: AgentVectorEnv([factory] * workers, seed=seed, processes=True)


@dataclass
class TrainingSummary:
    """What a training run produced."""

    partition: str
    variant: str
    output: Path
    policy: Path
    result: TrainResult
    final: dict[str, float] = field(default_factory=dict)

    def describe(self) -> str:
        """One-paragraph summary for the console."""
        f = self.final
        return (
            f"{self.partition} {self.variant}: {self.result.updates_done} updates, {self.result.agent_steps:,} agent-steps, "
            f"{self.result.env_steps:,} env steps, {self.result.wall_s / 60:.1f} min; last-10-update means: return/vehicle "
            f"{f.get('return_per_vehicle', math.nan):.1f}, CO2 {f.get('co2_g_per_vehicle', math.nan):.1f} g/vehicle, "
            f"throughput {f.get('throughput_veh_per_h', math.nan):.0f} controlled veh/h → {self.policy}"
        )


def _final_metrics(history: list[dict[str, float]], last: int = 10) -> dict[str, float]:
    rows = history[-last:]
    out = {}
    for name in ("return_per_vehicle", "co2_g_per_vehicle", "throughput_veh_per_h", "samples_per_s", "env_steps_per_s"):
        values = [r[name] for r in rows if r.get(name) == r.get(name) and r.get(name) is not None]
        out[name] = float(np.mean(values)) if values else math.nan
    return out


def train_policy(
    partition: str | int,
    variant: str,
    output: str | os.PathLike[str],
    *,
    workers: int = 2,
    resume: bool = False,
    ppo_overrides: dict[str, Any] | None = None,
    env_options: dict[str, Any] | None = None,
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
    init_from: str | os.PathLike[str] | None = None,
    teacher: str | None = None,
    teacher_steps: int = 2000,
    teacher_epochs: int = 30,
    teacher_progress: Callable[[str, int, int], None] | None = None,
) -> TrainingSummary:
    """Train and export the policy of one partition and variant.

    Parameters
    ----------
    partition
        Partition id or name.
    variant
        ``pi1`` or ``pi2``.
    output
        Run folder (checkpoint, log, config, and the exported policy files).
    workers
        SUMO environment processes.
    resume
        Continue the run in ``output``.
    ppo_overrides
        :class:`PPOConfig` fields to change.
    env_options
        :class:`~ecorust.rl.env.EcoDrivingEnv` options (``horizon_steps``, ``reward_sharing``, ...).
    progress
        Per-update callback (see :func:`ecorust.rl.ppo.train`).
    init_from
        A checkpoint (``checkpoint.pt``) whose networks start this run (warm start, e.g. from
        the 100 % adoption policy), or an exported policy folder whose actor does (the critic starts
        fresh; see :func:`ecorust.rl.ppo.warm_start`); ignored on resume.
    teacher, teacher_steps, teacher_epochs
        Warm start by behaviour cloning (:func:`ecorust.rl.teacher.behaviour_clone`): roll the
        teacher (``anticipate``) out for ``teacher_steps`` vector steps in the training
        environments, fit the networks to it for ``teacher_epochs`` epochs (written to
        ``output/teacher.pt``), then run PPO from there. Not with ``init_from``; skipped on resume.
    teacher_progress
        ``(stage, done, total)`` callback of the cloning stage.

    Returns
    -------
    TrainingSummary
    """
    from ecorust import scenarios
    from ecorust.rl.env import VARIANTS, _resolve_partition, with_alpha

    if variant not in VARIANTS:
        raise ConfigError(f"variant must be one of {sorted(VARIANTS)}, got `{variant}`")
    partition_id = _resolve_partition(partition)
    name = scenarios.partition_name(partition_id)
    env_options = dict(env_options or {})
    defaults = dict(SUMO_PPO_DEFAULTS)
    if env_options.get("residual_on"):
        from ecorust.rl.residual import ResidualBase

        ResidualBase(env_options["residual_on"])  # a bad rule spec fails here, not in a worker
        defaults["initial_action_mean"] = 0.0  # a residual policy starts as its rule
    config = PPOConfig(**{**defaults, **(ppo_overrides or {})})
    train_ids, held_out = split_environments()
    weights = with_alpha(VARIANTS[variant], env_options.get("alpha"))  # a bad α fails here, not in a worker
    metadata = {
        "partition": partition_id,
        "partition_name": name,
        "variant": variant,
        "reward": {"alpha": weights.alpha, "beta": weights.beta, "upsilon_mps": weights.upsilon_mps, "suite": env_options.get("suite", "neuralmoves")},
        "env_options": env_options,
        "held_out_environments": held_out.tolist(),
        "init_from": str(init_from) if init_from else None,
        "workers": workers,
    }
    make_env = make_vector_env(partition_id, variant, workers, env_options, train_ids)
    if teacher is not None and init_from is not None:
        raise ConfigError("give either a teacher (behaviour-cloning warm start) or init_from, not both")
    if teacher is not None and env_options.get("residual_on"):
        raise ConfigError("a residual policy starts as its rule already: drop --teacher or --residual-on")
    if teacher is not None and not resume:
        from ecorust.rl.teacher import behaviour_clone

        cloned = behaviour_clone(
            make_env, config, output, teacher=teacher, steps=teacher_steps, epochs=teacher_epochs,
            seed=config.seed, progress=teacher_progress,
        )
        init_from = cloned.checkpoint
        metadata["teacher"] = {
            "name": teacher, "steps": teacher_steps, "epochs": teacher_epochs, "samples": cloned.samples,
            "actor_mse": cloned.actor_mse, "critic_mse": cloned.critic_mse,
            "teacher_return_per_vehicle": cloned.teacher_return_per_vehicle,
            "teacher_co2_g_per_vehicle": cloned.teacher_co2_g_per_vehicle, "wall_s": round(cloned.wall_s, 1),
        }
        metadata["init_from"] = str(init_from)
        logger.info("behaviour cloning of `%s`: %d samples, actor MSE %.4f, %.0f s", teacher, cloned.samples, cloned.actor_mse, cloned.wall_s)
    result = train(
        make_env, config, output, resume=resume, progress=progress, metadata=metadata,
        init_from=None if resume else init_from,
    )
    final = _final_metrics(result.history)
    policy = _export(result.model, Path(output), metadata, config, result.updates_done, result.agent_steps, result.env_steps, result.wall_s, workers, final)
    return TrainingSummary(name, variant, Path(output), policy, result, final)


#: How a residual policy's action combines with its rule (:mod:`ecorust.rl.residual`).
_RESIDUAL_MEANING = {
    "anticipate": "; residual policy: u = clip(rule's u + mean, -1, 1)",
    "plan": "; residual policy on plan: accel = clip(plan's accel + (mean scaled as above), -max_decel, max_accel)",
}


def _export(model, output: Path, metadata: dict[str, Any], config: PPOConfig, updates: int, agent_steps: int,
            env_steps: int, wall_s: float, workers: int, final: dict[str, float]) -> Path:
    from ecorust.control import ACCEL_BOUNDS_MPS2, FEATURES
    from ecorust.rl.env import CRITIC_FEATURES, FEATURE_BOUNDS
    from ecorust.rl.policy import export_policy, git_commit
    from ecorust.rl.residual import residual_kind

    residual_on = (metadata.get("env_options") or {}).get("residual_on")
    policy_metadata = {
        **metadata,
        "observation": {
            "features": list(FEATURES),
            "bounds": FEATURE_BOUNDS.tolist(),
            "normalisation": "see ecorust.control.observation (each feature's scale is in its module docstring)",
            "critic_features": list(CRITIC_FEATURES),
        },
        "action": {
            "max_accel_mps2": float(ACCEL_BOUNDS_MPS2[1]),
            "max_decel_mps2": float(-ACCEL_BOUNDS_MPS2[0]),
            "meaning": "u in [-1, 1]; accel = u*max_accel for u >= 0, u*max_decel for u < 0 (deterministic: clipped mean)"
            + (_RESIDUAL_MEANING[residual_kind(residual_on)] if residual_on else ""),
            "residual_on": residual_on,
        },
        "training": {
            "ppo": config.to_dict(),
            "updates": updates,
            "agent_steps": agent_steps,
            "env_steps": env_steps,
            "wall_s": round(wall_s, 1),
            "workers": workers,
            "final": final,
        },
        "commit": git_commit(),
    }
    return export_policy(model, output, policy_metadata)


def export_checkpoint(run: str | os.PathLike[str], output: str | os.PathLike[str] | None = None) -> Path:
    """Export the policy of a run folder's latest checkpoint (e.g. after the run was killed).

    Parameters
    ----------
    run
        Run folder with ``checkpoint.pt`` and ``log.csv``.
    output
        Where to write the policy files (default: ``run``).
    """
    import torch

    from ecorust.rl.ppo import ActorCritic, _read_log, load_checkpoint

    run = Path(run)
    state = load_checkpoint(run / "checkpoint.pt")
    config = PPOConfig.from_dict(state["config"])
    model = ActorCritic(state["obs_dim"], state["state_dim"], config)
    model.load_state_dict(state["model"])
    history = _read_log(run / "log.csv", upto=int(state["update"]))
    meta = state.get("metadata", {})
    workers = int(json.loads((run / "config.json").read_text()).get("workers", 0)) if (run / "config.json").is_file() else 0
    return _export(model, Path(output or run), meta, config, int(state["update"]), int(state["agent_steps"]),
                   int(state["env_steps"]), float(state["wall_s"]), workers, _final_metrics(history))


@dataclass
class ComputeEstimate:
    """Estimated cost of training ``jobs`` policies."""

    jobs: int
    updates: int
    seconds_per_update: float
    workers: int

    @property
    def total_hours(self) -> float:
        return self.jobs * self.updates * self.seconds_per_update / 3600.0

    def describe(self) -> str:
        return (
            f"compute estimate: {self.jobs} policies × {self.updates} updates × {self.seconds_per_update:.1f} s/update "
            f"(measured now with {self.workers} workers on {os.cpu_count()} cores) ≈ {self.total_hours:.1f} h "
            f"({self.total_hours / 24:.1f} days). The study trained on a cluster; expect this machine to be the bottleneck."
        )


def estimate_compute(jobs: int, ppo_overrides: dict[str, Any], workers: int, env_options: dict[str, Any] | None = None, probe_updates: int = 1) -> ComputeEstimate:
    """Measure one short PPO update on partition 21 and extrapolate to ``jobs`` full runs."""
    config = PPOConfig(**{**SUMO_PPO_DEFAULTS, **ppo_overrides})
    probe = PPOConfig(**{**config.to_dict(), "updates": probe_updates, "adam_betas": config.adam_betas})
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        train(make_vector_env(21, "pi1", workers, env_options), probe, tmp)
        seconds = (time.perf_counter() - start) / probe_updates
    return ComputeEstimate(jobs, config.updates, seconds, workers)
