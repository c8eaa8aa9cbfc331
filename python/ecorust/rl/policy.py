"""Trained eco-driving policies: export to safetensors + JSON, and batched numpy inference.

A policy on disk is a folder (or a pair of files sharing a stem) with

- ``policy.safetensors``: the actor's float32 tensors ``actor.{i}.weight`` / ``actor.{i}.bias``
  (``i`` counts linear layers from 0; tanh between them, none after the last) and ``log_std``;
- ``policy.json``: metadata — ``format`` (``ecorust-policy/1``), partition, variant, the
  observation spec with each feature's normalisation, the action bounds (m/s²), the PPO
  configuration, the git commit and the training environment steps.

Inference (:class:`Policy`) is a float32 numpy forward over a batch of observations, without
torch, equal to the torch forward to 1e-5 (tested). The deterministic action is the Gaussian's
mean clipped to [-1, 1]; it maps to an acceleration with the bounds of the metadata: ``u ≥ 0``
→ ``u · max_accel``, ``u < 0`` → ``u · max_decel``.
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ecorust.exceptions import ConfigError, ModelError

__all__ = ["Policy", "export_policy", "POLICY_FORMAT", "git_commit", "policy_metadata_path"]

POLICY_FORMAT = "ecorust-policy/1"
WEIGHTS_FILE = "policy.safetensors"
METADATA_FILE = "policy.json"


def git_commit(repo: str | os.PathLike[str] | None = None) -> str | None:
    """The current git commit of the source tree, or ``None`` outside a git checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=repo or Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _paths(path: str | os.PathLike[str]) -> tuple[Path, Path]:
    path = Path(path)
    if path.suffix == ".json":
        return path.with_suffix(".safetensors"), path
    if path.suffix == ".safetensors":
        return path, path.with_suffix(".json")
    return path / WEIGHTS_FILE, path / METADATA_FILE


def policy_metadata_path(path: str | os.PathLike[str]) -> Path:
    """The ``policy.json`` of a policy folder, or of its ``.json``/``.safetensors`` file."""
    return _paths(path)[1]


def export_policy(model: Any, path: str | os.PathLike[str], metadata: dict[str, Any]) -> Path:
    """Write the actor of a trained :func:`ecorust.rl.ppo.ActorCritic` as a policy folder.

    Parameters
    ----------
    model
        The torch actor-critic (its ``actor`` ``Sequential`` of ``Linear``/``Tanh`` and ``log_std``).
    path
        Output folder (created), or a ``.json``/``.safetensors`` path naming the pair of files.
    metadata
        JSON-ready fields: at least ``observation`` (the spec) and ``action`` (bounds); the
        partition, variant, PPO configuration and training steps are expected too. ``format``,
        ``layers`` and ``commit`` (when not given) are filled in.

    Returns
    -------
    Path
        The metadata file written.
    """
    import torch
    from safetensors.numpy import save_file

    for required in ("observation", "action"):
        if required not in metadata:
            raise ConfigError(f"policy metadata needs `{required}`; got keys {sorted(metadata)}")
    tensors: dict[str, np.ndarray] = {}
    linear = [m for m in model.actor if isinstance(m, torch.nn.Linear)]
    for i, layer in enumerate(linear):
        tensors[f"actor.{i}.weight"] = layer.weight.detach().cpu().numpy().astype(np.float32)
        tensors[f"actor.{i}.bias"] = layer.bias.detach().cpu().numpy().astype(np.float32)
    tensors["log_std"] = model.log_std.detach().cpu().numpy().astype(np.float32)
    weights_path, metadata_path = _paths(path)
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(metadata)
    meta["format"] = POLICY_FORMAT
    meta["layers"] = [list(tensors[f"actor.{i}.weight"].shape) for i in range(len(linear))]
    meta.setdefault("commit", git_commit())
    save_file(tensors, str(weights_path), metadata={"format": POLICY_FORMAT})
    metadata_path.write_text(json.dumps(meta, indent=2, sort_keys=True))
    return metadata_path


@dataclass
class Policy:
    """A loaded policy: numpy weights and metadata; batched deterministic inference.

    Examples
    --------
    >>> import numpy as np
    >>> policy = Policy(weights=[np.eye(2, dtype=np.float32)], biases=[np.zeros(2, np.float32)],
    ...                 metadata={"action": {"max_accel_mps2": 2.0, "max_decel_mps2": 3.0}})
    >>> policy.act(np.array([[0.5, -2.0]], dtype=np.float32))
    array([[ 0.5, -1. ]], dtype=float32)
    """

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    metadata: dict[str, Any]
    path: Path | None = None
    _base: Any = field(default=None, repr=False, compare=False)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Policy:
        """Read a policy folder (or its ``.json``/``.safetensors`` file); raises :class:`ModelError`."""
        from safetensors import SafetensorError
        from safetensors.numpy import load_file

        weights_path, metadata_path = _paths(path)
        if not weights_path.is_file() or not metadata_path.is_file():
            raise ModelError(f"policy `{path}` needs both `{weights_path.name}` and `{metadata_path.name}`")
        try:
            metadata = json.loads(metadata_path.read_text())
        except json.JSONDecodeError as error:
            raise ModelError(f"policy metadata `{metadata_path}` is not JSON: {error}") from error
        if metadata.get("format") != POLICY_FORMAT:
            raise ModelError(f"policy `{metadata_path}` has format `{metadata.get('format')}`, expected `{POLICY_FORMAT}`")
        try:
            tensors = load_file(str(weights_path))
        except (SafetensorError, OSError) as error:
            raise ModelError(f"cannot read policy weights `{weights_path}`: {error}") from error
        count = len(metadata.get("layers", []))
        try:
            weights = [tensors[f"actor.{i}.weight"].astype(np.float64) for i in range(count)]
            biases = [tensors[f"actor.{i}.bias"].astype(np.float64) for i in range(count)]
        except KeyError as error:
            raise ModelError(f"policy weights `{weights_path}` lack tensor {error}") from error
        for i in range(1, count):
            if weights[i].shape[1] != weights[i - 1].shape[0]:
                raise ModelError(f"policy `{weights_path}`: layer {i} input {weights[i].shape[1]} ≠ layer {i - 1} output {weights[i - 1].shape[0]}")
        return cls(weights, biases, metadata, metadata_path)

    @property
    def obs_dim(self) -> int:
        """Length of one observation vector."""
        return int(self.weights[0].shape[1])

    def mean(self, obs: np.ndarray) -> np.ndarray:
        """The actor's Gaussian mean, ``float32[N, action_dim]`` for ``obs`` ``[N, obs_dim]``."""
        # float64 accumulation: the result is within float32 rounding of the exact forward.
        h = np.asarray(obs, dtype=np.float64)
        if h.ndim != 2 or h.shape[1] != self.obs_dim:
            raise ConfigError(f"policy observations must have shape (N, {self.obs_dim}), got {h.shape}")
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w.T + b
            if i < last:
                np.tanh(h, out=h)
        return h.astype(np.float32)

    @property
    def residual_on(self) -> str | None:
        """The rule spec of a residual policy (metadata ``action.residual_on``), or ``None``."""
        return self.metadata.get("action", {}).get("residual_on") or None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic normalised actions in [-1, 1], ``float32[N, action_dim]``.

        A residual policy on ``anticipate`` adds its rule's normalised action to the network's
        mean before clipping, as in training. A residual policy on ``plan`` needs the live
        simulation (the planner's queue and plans): drive it through
        :class:`ecorust.rl.controller.PolicyController` (``policy:PATH``), which adds ``plan``'s
        acceleration (:mod:`ecorust.rl.residual`).
        """
        mean = self.mean(obs)
        from ecorust.rl.residual import residual_kind

        base = self.residual_on
        if residual_kind(base) == "plan":
            raise ConfigError(f"policy `{self.path}` is residual on `{base}`: it needs a simulation; use controller `policy:PATH`")
        if base:
            from ecorust.rl.teacher import parse_base

            if self._base is None:
                self._base = parse_base(base)
            mean = mean + self._base(np.asarray(obs))[:, None].astype(np.float32)
        return np.clip(mean, -1.0, 1.0)

    def accelerations(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic accelerations (m/s²), ``float32[N]``, within the metadata's bounds."""
        u = self.act(obs)[:, 0]
        bounds = self.metadata["action"]
        return np.where(u >= 0.0, u * float(bounds["max_accel_mps2"]), u * float(bounds["max_decel_mps2"])).astype(np.float32)
