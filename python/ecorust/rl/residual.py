"""The rule under a residual policy: ``anticipate[:SETTINGS]`` or ``plan[:SETTINGS]``.

A residual policy's network corrects a rule, so that a network that outputs 0 drives exactly
like the rule and PPO starts from a competent driver (residual policy learning):

``anticipate`` (the signal-anticipation rule of :mod:`ecorust.rl.teacher`, a function of the
    observation): the correction is added in the normalised action space,
    ``u = clip(u_rule + u_net, −1, 1)``, ``a = action_to_accel(u)`` — the shipped policies of
    2026-12-13 were trained so.
``plan`` (controller ``plan`` of :mod:`ecorust.control.plan`, the model-based eco-approach
    planner; stateful: it keeps each vehicle's plan and reads the queue from the live
    :class:`ecorust.sumo.Simulation`): the correction is added in acceleration space,
    ``a = clip(a_plan + action_to_accel(u_net), a_min, a_max)`` with the action's own scale
    (2 m/s² up, 3 m/s² down, :data:`ecorust.control.ACCEL_BOUNDS_MPS2`). With ``u_net = 0`` this
    is ``plan``'s command clipped to the bounds, which is what :class:`~ecorust.sumo.Simulation`
    applies for ``plan`` itself, so a zero network drives like ``plan`` to the bit (tested). The
    planner is called once per step for all controlled vehicles of the rule, as controller
    ``plan`` is, and plans them with its own settings (the spec's; its default suite is
    ``neuralmoves`` at 20 °C / 50 %, the environment's default reward condition).

Where the network gives no action (``NaN``) the vehicle is left to SUMO for that step.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ecorust.control import ACCEL_BOUNDS_MPS2
from ecorust.exceptions import ConfigError

__all__ = ["ResidualBase", "residual_base", "residual_kind", "plan_corrected", "action_to_accel", "KNOWN"]

#: Rules a residual policy can sit on.
KNOWN = "anticipate[:SETTINGS] or plan[:SETTINGS]"


def action_to_accel(u: np.ndarray) -> np.ndarray:
    """Map normalised actions in [-1, 1] to accelerations (m/s²) within ``ACCEL_BOUNDS_MPS2``."""
    low, high = ACCEL_BOUNDS_MPS2
    u = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
    return np.where(u >= 0.0, u * high, -u * low)


def residual_kind(spec: str | None) -> str | None:
    """``"anticipate"``, ``"plan"`` or ``None`` (no rule) for a ``residual_on`` spec.

    Raises
    ------
    ConfigError
        An unknown rule name.
    """
    if not spec:
        return None
    name = str(spec).partition(":")[0]
    if name not in ("anticipate", "plan"):
        raise ConfigError(f"unknown rule `{spec}` for a residual policy; known: {KNOWN}")
    return name


class ResidualBase:
    """The rule of a residual policy, applied to a step's controlled vehicles.

    Parameters
    ----------
    spec
        ``anticipate[:SETTINGS]`` or ``plan[:SETTINGS]`` (bad settings raise :class:`ConfigError`
        here, not in a worker).
    """

    def __init__(self, spec: str):
        self.spec = str(spec)
        self.kind = residual_kind(self.spec)
        argument = self.spec.partition(":")[2] or None
        if self.kind == "plan":
            from ecorust.control.plan import PlanController, parse_plan

            self._plan: Any = PlanController(parse_plan(argument))
            self._rule = None
        else:
            from ecorust.rl.teacher import parse_base

            self._plan = None
            self._rule = parse_base(self.spec)

    def reset(self, seed: int, context: dict[str, Any] | None = None) -> None:
        """Start a run (``plan`` needs the live simulation: ``context["simulation"]`` or the process's)."""
        if self._plan is not None:
            self._plan.reset(seed, context)

    def accelerations(self, observations: np.ndarray, vehicle_ids: Sequence[str], u_net: np.ndarray) -> np.ndarray:
        """Accelerations (m/s², ``NaN`` where ``u_net`` is ``NaN``) of the rule corrected by ``u_net``.

        ``observations`` and ``vehicle_ids`` are all the controlled vehicles of the step (the
        planner keeps only the plans of the vehicles it is given).
        """
        u_net = np.asarray(u_net, dtype=np.float64).reshape(-1)
        if len(u_net) != len(observations):
            raise ConfigError(f"residual `{self.spec}`: {len(u_net)} corrections for {len(observations)} vehicles")
        if len(u_net) == 0:
            return np.zeros(0)
        if self._plan is not None:
            accel = plan_corrected(self._plan.act(observations, vehicle_ids), u_net)
        else:
            accel = action_to_accel(np.clip(self._rule(np.asarray(observations)) + np.nan_to_num(u_net), -1.0, 1.0))
        return np.where(np.isnan(u_net), np.nan, accel)


def plan_corrected(plan_accel: np.ndarray, u_net: np.ndarray) -> np.ndarray:
    """``clip(a_plan + action_to_accel(u_net), a_min, a_max)`` (``NaN`` corrections count as 0)."""
    low, high = ACCEL_BOUNDS_MPS2
    correction = action_to_accel(np.nan_to_num(np.asarray(u_net, dtype=np.float64).reshape(-1)))
    return np.clip(np.asarray(plan_accel, dtype=np.float64) + correction, low, high)


def residual_base(spec: str | None) -> ResidualBase | None:
    """A :class:`ResidualBase` for a spec, or ``None`` for no rule."""
    return ResidualBase(spec) if residual_kind(spec) else None
