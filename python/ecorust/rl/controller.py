"""Learned policies as :mod:`ecorust.control` controllers: ``policy:PATH`` and ``policy:auto``.

``policy:PATH``
    One exported policy (a folder with ``policy.safetensors`` + ``policy.json``, or one of the
    two files) drives every controlled vehicle. A residual policy on ``plan`` runs the planner
    underneath and corrects its acceleration (:mod:`ecorust.rl.residual`).
``policy:auto`` / ``policy:auto:pi1`` / ``policy:auto:pi2`` / ``policy:auto:pi2@DIR``
    Picks, per controlled vehicle, the shipped policy of its partition: the scenario's adoption
    level (:attr:`Scenario.penetration`, which must be an adoption level) and the lane/phase
    class of the approach it is on (lanes from the observation's ``lane_count`` feature, phases
    from the scenario's legs with that many incoming lanes, highest phase count). Variant π¹ by
    default. Policies are looked up in ``DIR/<partition name>/<variant>/`` (default
    ``data/policies``). A policy is used only where ``DIR/selection.json`` lists its partition
    and variant as shipped (held-out evaluation at least as good as ``plan`` within its 95 %
    interval; see ``data/policies/README.md``); every other partition is driven by controller
    ``plan`` (:mod:`ecorust.control.plan`) — never by human driving — and one log line per
    partition says so. The vehicles driven by ``plan`` and those of residual policies on ``plan``
    with the same settings share one planner (one kernel call per step; they see each other's
    plans, as in controller ``plan``).

:mod:`ecorust.control` registers ``policy`` explicitly (its factory calls
:func:`policy_controller`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ecorust.control import FEATURES, Controller
from ecorust.datasets.resources import data_path
from ecorust.exceptions import ConfigError
from ecorust.rl.policy import Policy

__all__ = ["PolicyController", "AutoPolicyController", "policy_controller", "POLICY_DATA", "policy_path", "shipped_partitions"]

logger = logging.getLogger(__name__)

#: The shipped policies: ``data/policies/<partition name>/<variant>/policy.{safetensors,json}``.
POLICY_DATA = Path(os.environ.get("ECORUST_POLICIES", data_path("policies")))
_LANE_COUNT = FEATURES.index("lane_count")


def policy_path(partition_name: str, variant: str, root: str | os.PathLike[str] | None = None) -> Path:
    """Folder of the shipped policy of a partition and variant (it may not exist)."""
    return Path(root or POLICY_DATA) / partition_name / variant


def shipped_partitions(root: str | os.PathLike[str] | None = None) -> dict[str, list[str]]:
    """Variant → partition names whose policy ``policy:auto`` uses (``DIR/selection.json``).

    A missing file means none: ``policy:auto`` then drives every partition with ``plan``.

    Raises
    ------
    ConfigError
        The file exists but is not ``{"pi1": [names], "pi2": [names]}``.
    """
    import json

    path = Path(root or POLICY_DATA) / "selection.json"
    if not path.is_file():
        return {"pi1": [], "pi2": []}
    try:
        data = json.loads(path.read_text())
        return {variant: [str(name) for name in data.get(variant, [])] for variant in ("pi1", "pi2")}
    except (ValueError, AttributeError, TypeError) as error:
        raise ConfigError(f"{path}: expected {{\"pi1\": [partition names], \"pi2\": [...]}} ({error})") from error


_PLAN_LOGGED: set[tuple[str, str]] = set()


class PolicyController(Controller):
    """One trained policy for every controlled vehicle.

    Parameters
    ----------
    policy
        A loaded :class:`~ecorust.rl.policy.Policy` or a path to one.
    """

    def __init__(self, policy: Policy | str | os.PathLike[str]):
        from ecorust.rl.residual import ResidualBase, residual_kind

        self.policy = policy if isinstance(policy, Policy) else Policy.load(policy)
        self.name = f"policy:{self.policy.path}" if self.policy.path else "policy"
        # A residual policy on `plan` corrects the planner's command (ecorust.rl.residual).
        spec = self.policy.residual_on
        self._residual = ResidualBase(spec) if residual_kind(spec) == "plan" else None

    def reset(self, seed: int, context: dict[str, Any] | None = None) -> None:
        if self._residual is not None:
            self._residual.reset(seed, context)

    def act(self, observations: np.ndarray, vehicle_ids: Sequence[str]) -> np.ndarray:
        if len(observations) == 0:
            return np.zeros(0)
        if self._residual is not None:
            return self._residual.accelerations(observations, vehicle_ids, self.policy.mean(observations)[:, 0])
        return self.policy.accelerations(observations).astype(np.float64)


class AutoPolicyController(Controller):
    """Per-vehicle choice of the shipped policy of the vehicle's partition (see the module doc).

    Parameters
    ----------
    variant
        ``pi1`` or ``pi2``.
    root
        Folder of the policy set (default :data:`POLICY_DATA`).
    """

    def __init__(self, variant: str = "pi1", root: str | os.PathLike[str] | None = None, plan: str | None = None):
        if variant not in ("pi1", "pi2"):
            raise ConfigError(f"policy:auto variant must be `pi1` or `pi2`, got `{variant}`")
        from ecorust.control.plan import PlanController, parse_plan

        self.variant = variant
        self.root = Path(root) if root is not None else POLICY_DATA
        self.name = f"policy:auto:{variant}"
        self._shipped = set(shipped_partitions(self.root)[variant])
        self._plan = PlanController(parse_plan(plan))
        # Planners by settings: the one that drives the partitions without a policy, and those
        # under residual policies on `plan` (the same planner where the settings agree, so its
        # vehicles see each other's plans).
        self._planners: dict[Any, PlanController] = {self._plan.settings: self._plan}
        self._context: dict[str, Any] | None = None
        self._seed = 0
        self._by_lanes: dict[int, Policy | None] = {}
        self._phases_by_lanes: dict[int, int] = {}
        self._penetration = 1.0
        self._cache: dict[str, Policy | None] = {}

    def reset(self, seed: int, context: dict[str, Any] | None = None) -> None:
        scenario = (context or {}).get("scenario")
        if scenario is None:
            raise ConfigError("policy:auto needs the scenario in the controller context")
        self._penetration = float(scenario.penetration)
        phases: dict[int, int] = {}
        for leg in scenario.legs:
            if leg.num_lane_in > 0:
                phases[leg.num_lane_in] = max(phases.get(leg.num_lane_in, 1), int(leg.phase_count or 1))
        self._phases_by_lanes = phases
        self._by_lanes = {}
        self._seed, self._context = seed, context
        for planner in self._planners.values():
            planner.reset(seed, context)

    def _policy_for_lanes(self, lanes: int) -> Policy | None:
        """The shipped policy of the partition of ``lanes``-lane approaches, or ``None`` (→ ``plan``)."""
        if lanes in self._by_lanes:
            return self._by_lanes[lanes]
        from ecorust import scenarios

        phases = self._phases_by_lanes.get(lanes, max(self._phases_by_lanes.values(), default=1))
        partition = int(scenarios.partition_of(lanes, phases, self._penetration, strict=True))
        name = scenarios.partition_name(partition)
        if name not in self._cache:
            path = policy_path(name, self.variant, self.root)
            usable = name in self._shipped and (path / "policy.json").is_file()
            self._cache[name] = Policy.load(path) if usable else None
        policy = self._cache[name]
        if policy is None and (name, self.variant) not in _PLAN_LOGGED:
            _PLAN_LOGGED.add((name, self.variant))
            logger.info(
                "policy:auto: partition `%s` has no shipped %s policy that beats `plan` on its held-out environments: using `plan`",
                name, self.variant,
            )
        self._by_lanes[lanes] = policy
        return policy

    def _planner_for(self, spec: str) -> PlanController:
        """The planner under a residual policy on ``spec`` (``plan[:SETTINGS]``), reset for this run."""
        from ecorust.control.plan import PlanController, parse_plan

        settings = parse_plan(spec.partition(":")[2] or None)
        if settings not in self._planners:
            planner = self._planners[settings] = PlanController(settings)
            planner.reset(self._seed, self._context)
        return self._planners[settings]

    def act(self, observations: np.ndarray, vehicle_ids: Sequence[str]) -> np.ndarray:
        from ecorust.rl.residual import plan_corrected, residual_kind

        out = np.full(len(observations), np.nan)
        if len(observations) == 0:
            return out
        lanes = np.maximum(np.rint(observations[:, _LANE_COUNT] * 6.0).astype(np.int64), 1)
        # Per planner: its vehicles and their corrections (0 where `plan` drives alone).
        planned: dict[int, tuple[PlanController, np.ndarray, np.ndarray]] = {}

        def add(planner: PlanController, rows: np.ndarray, u_net: np.ndarray) -> None:
            _, old_rows, old_u = planned.get(id(planner), (planner, np.zeros(0, np.int64), np.zeros(0)))
            planned[id(planner)] = (planner, np.concatenate([old_rows, rows]), np.concatenate([old_u, u_net]))

        for count in np.unique(lanes):
            policy = self._policy_for_lanes(int(count))
            rows = np.flatnonzero(lanes == count)
            if policy is None:
                add(self._plan, rows, np.zeros(len(rows)))
            elif residual_kind(policy.residual_on) == "plan":
                add(self._planner_for(policy.residual_on), rows, policy.mean(observations[rows])[:, 0].astype(np.float64))
            else:
                out[rows] = policy.accelerations(observations[rows])
        for planner, rows, u_net in planned.values():
            # Where `plan` drives alone (u_net = 0) this is its command clipped to the bounds,
            # which is what the simulation applies for `plan` itself.
            out[rows] = plan_corrected(planner.act(observations[rows], [vehicle_ids[i] for i in rows]), u_net)
        return out


def policy_controller(argument: str | None) -> Controller:
    """Factory of the ``policy`` prefix: ``policy:PATH`` or ``policy:auto[:pi1|pi2][@DIR]``."""
    if not argument:
        raise ConfigError("controller `policy` needs a path or `auto`: `policy:PATH`, `policy:auto[:pi1|pi2][@DIR]`")
    if argument == "auto" or argument.startswith("auto:") or argument.startswith("auto@"):
        rest = argument[4:].lstrip(":")
        variant, _, root = rest.partition("@")
        return AutoPolicyController(variant or "pi1", root or None)
    return PolicyController(argument)
