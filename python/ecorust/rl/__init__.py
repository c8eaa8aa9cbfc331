"""Eco-driving reinforcement learning: multi-agent environment, multi-task PPO, policy export.

Modules
-------
:mod:`ecorust.rl.env`
    The PettingZoo Parallel environment on the SUMO layer (:class:`~ecorust.rl.env.EcoDrivingEnv`),
    its reward and action scaling.
:mod:`ecorust.rl.vector`
    :class:`~ecorust.rl.vector.AgentVectorEnv`: all agents of several environments batched into
    arrays for one shared policy (worker processes; a dead worker's environment is replaced).
:mod:`ecorust.rl.ppo`
    PPO in one readable module (CleanRL manner): hyperparameters, rollouts, GAE, losses,
    checkpoints, CSV log.
:mod:`ecorust.rl.training`
    Training one partition's policy (environments, PPO run, export): the library behind
    ``ecorust train``.
:mod:`ecorust.rl.teacher`
    A signal-anticipation rule and behaviour cloning of it into a policy (warm start).
:mod:`ecorust.rl.policy`
    Export to safetensors + JSON metadata, and batched numpy inference (no torch needed).
:mod:`ecorust.rl.controller`
    The ``policy:PATH`` and ``policy:auto`` controllers (registered in :mod:`ecorust.control`).
:mod:`ecorust.rl.evaluate`
    Held-out evaluation of trained policies against ``human`` and ``glosa``.
:mod:`ecorust.rl.toy`
    A tiny vectorised red-light approach environment with a known optimum, used for the PPO
    learning check and the training benchmark.

torch and libsumo are imported lazily, so importing this package is cheap.
"""

from __future__ import annotations

__all__: list[str] = []
