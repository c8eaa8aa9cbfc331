"""Controllers of the eco-driving vehicles: one vectorised interface, a registry, built-ins.

A controller maps the observations of all controlled vehicles at one step (a float32 matrix,
see :mod:`ecorust.control.observation`) to their longitudinal accelerations (m/s²) in one call.
``NaN`` means "leave this vehicle to SUMO's car-following model this step".
:class:`ecorust.sumo.Simulation` applies the rest with the study's hierarchical rule: when
SUMO's lane-change model (LC2013) wants a lane change, it controls the vehicle for that step;
otherwise the acceleration is clipped to the comfort bounds, turned into next step's target
speed (never above the speed limit) and applied with ``setSpeed``, under SUMO's safe-speed and
red-light checks (no collisions, no red-light running).

Built-in controllers (``get_controller(name)``):

``human``
    No control: everybody drives IDM (the study's baseline π_b).
``glosa``
    SUMO's own GLOSA device on the eco-driving vehicles (``device.glosa``), a model-based
    eco-driving baseline. No Python per step.
``random[:SEED]``
    Uniform random accelerations within the comfort bounds with full observation building
    (benchmarks, tests).
``constant:ACCEL``
    The same acceleration for every controlled vehicle (tests).
``brisk[:accel=A]``
    No planning: the eco-driving vehicles drive SUMO's IDM, with the IDM's maximum acceleration
    raised to ``A`` m/s² (default 2, the comfort bound) while they are on the modeled approaches,
    where the other controllers command them. The capacity baseline of ``plan``: what
    accelerating as hard as a controlled vehicle may, without any anticipation, does.

``plan[:SETTINGS]``
    Model-based eco-approach planning against the scoring suite's rates
    (:mod:`ecorust.control.plan`, Rust kernel).
``anticipate[:SETTINGS]``
    The signal-anticipation rule (:mod:`ecorust.rl.teacher`).
``policy:PATH`` / ``policy:auto``
    Learned policies (:mod:`ecorust.rl.controller`); partitions without a shipped policy that
    beats ``plan`` use ``plan``.

Every built-in is registered here explicitly; the factories import their module on first use
(so importing :mod:`ecorust.control` imports neither :mod:`ecorust.rl` nor torch, and there is no
import cycle: ``ecorust.rl`` imports ``ecorust.control``, never the reverse at import time). A
module that fails to import raises when its controller is asked for — nothing is skipped
silently. Other code adds prefixes with :func:`register_controller`; then
``get_controller("name:ARG")`` calls the factory with ``"ARG"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from typing import Any

import numpy as np

from ecorust.control.observation import FEATURES, OBSERVATION_SIZE, ObservationBuilder
from ecorust.exceptions import ConfigError

__all__ = [
    "Controller",
    "HumanController",
    "GlosaController",
    "RandomController",
    "ConstantController",
    "BriskController",
    "register_controller",
    "parse_settings_spec",
    "get_controller",
    "available_controllers",
    "FEATURES",
    "OBSERVATION_SIZE",
    "ObservationBuilder",
    "ACCEL_BOUNDS_MPS2",
]

#: Comfort bounds of the commanded acceleration (m/s²): (−3, 2). The lower bound is a firm but
#: comfortable braking level (below SUMO's 4.5 m/s² passenger-car default decel), the upper one
#: a brisk urban acceleration.
ACCEL_BOUNDS_MPS2 = (-3.0, 2.0)


class Controller:
    """Base class of controllers.

    Attributes
    ----------
    name
        Identifier written to results (``human``, ``glosa``, ``policy:...``).
    needs_observations
        Whether :meth:`act` is called each step (``False``: the simulation runs without
        Python per step).
    sumo_device
        A SUMO device to give the eco-driving vehicles (``"glosa"``) or ``None``.
    controls_vehicles
        Whether eco-driving vehicles count as ``controlled`` in trajectories.
    idm_accel_mps2
        ``None``, or the IDM maximum acceleration (m/s²) SUMO gives each controlled vehicle
        while it is observed (on the modeled approaches); its own is restored when it leaves
        them (:class:`BriskController`). For controllers that leave their vehicles to SUMO
        (``act`` returns ``NaN``) and need ``needs_observations``.
    """

    name = "controller"
    needs_observations = True
    sumo_device: str | None = None
    controls_vehicles = True
    idm_accel_mps2: float | None = None

    def reset(self, seed: int, context: dict[str, Any] | None = None) -> None:
        """Called at the start of every simulation (seed it, read the scenario context)."""

    def act(self, observations: np.ndarray, vehicle_ids: Sequence[str]) -> np.ndarray:
        """Accelerations (m/s²) for the rows of ``observations``; ``NaN`` = leave to SUMO.

        Parameters
        ----------
        observations
            ``(n, OBSERVATION_SIZE)`` float32.
        vehicle_ids
            SUMO ids of the rows (for stateful controllers).
        """
        return np.full(len(observations), np.nan)

    def sumo_options(self) -> list[str]:
        """Extra SUMO command-line options this controller needs (``[]``: none)."""
        return []

    def __repr__(self) -> str:
        return f"<controller {self.name}>"


class HumanController(Controller):
    """Nobody is controlled: every vehicle drives SUMO's IDM (baseline π_b)."""

    name = "human"
    needs_observations = False
    controls_vehicles = False


class GlosaController(Controller):
    """SUMO's GLOSA device on the eco-driving vehicles (green-light optimal speed advisory).

    ``glosa:max_speedfactor=1.0,min_speed=5`` sets SUMO's ``--device.glosa.max-speedfactor``
    (SUMO's default 1.1: an equipped vehicle may drive up to 10 % above the speed limit to make
    a green) and ``--device.glosa.min-speed`` (default 5 m/s, the lowest advised coasting speed);
    plain ``glosa`` keeps SUMO's defaults.

    The device advises only at the control-active intersection ``TL``, like every other
    controller here: the ghost neighbours' lights get SUMO's per-light ``device.glosa.range``
    parameter 0. Without it (``glosa:ghosts=1``, the behaviour before 2026-12-24) the device also
    eco-drives the vehicles through the ghost on the feeder and on the exit, which shortens the
    upstream wait and smooths the arrivals, a gain at the neighbour that a per-intersection
    assessment would count twice (issue-13 note, session 14).
    """

    name = "glosa"
    needs_observations = False
    sumo_device = "glosa"
    OPTIONS = {"max_speedfactor": "--device.glosa.max-speedfactor", "min_speed": "--device.glosa.min-speed"}
    #: Settings of the spec that are not SUMO options.
    LOCAL = {"ghosts"}

    def __init__(self, options: dict[str, float] | None = None):
        options = dict(options or {})
        self.ghosts = bool(options.pop("ghosts", 0.0))
        self.options = options

    def sumo_options(self) -> list[str]:
        """SUMO command-line options of the device settings given in the spec."""
        return [item for key, value in sorted(self.options.items()) for item in (self.OPTIONS[key], f"{value:g}")]


class RandomController(Controller):
    """Uniform random accelerations within :data:`ACCEL_BOUNDS_MPS2` (seeded)."""

    name = "random"

    def __init__(self, seed: int | None = None):
        self._base_seed = seed
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int, context: dict[str, Any] | None = None) -> None:
        self._rng = np.random.default_rng(seed if self._base_seed is None else (self._base_seed, seed))

    def act(self, observations: np.ndarray, vehicle_ids: Sequence[str]) -> np.ndarray:
        low, high = ACCEL_BOUNDS_MPS2
        return self._rng.uniform(low, high, size=len(observations))


class ConstantController(Controller):
    """The same acceleration (m/s²) for every controlled vehicle."""

    def __init__(self, acceleration_mps2: float):
        if not math.isfinite(acceleration_mps2):
            raise ConfigError(f"constant controller needs a finite acceleration, got `{acceleration_mps2}`")
        self.acceleration_mps2 = float(acceleration_mps2)
        self.name = f"constant:{acceleration_mps2:g}"

    def act(self, observations: np.ndarray, vehicle_ids: Sequence[str]) -> np.ndarray:
        return np.full(len(observations), self.acceleration_mps2)


class BriskController(Controller):
    """IDM drivers that accelerate harder: the capacity baseline of ``plan``.

    Every controlled vehicle is left to SUMO's IDM (``act`` returns ``NaN``), but while it is on
    the modeled approaches its IDM maximum acceleration is ``accel_mps2`` (default the upper
    comfort bound, 2 m/s²) instead of its calibrated one (0.745 m/s² for the cars); the
    simulation restores its own when it leaves them. ``plan`` commands accelerations up to the
    same bound (:attr:`ecorust.sumo.Scenario.lift_accel_limit`), so ``plan`` − ``brisk`` is what
    the planning adds beyond discharging queues faster.
    """

    def __init__(self, accel_mps2: float = ACCEL_BOUNDS_MPS2[1]):
        if not (math.isfinite(accel_mps2) and accel_mps2 > 0.0):
            raise ConfigError(f"controller `brisk`: `accel` must be finite and > 0, got {accel_mps2}")
        self.idm_accel_mps2 = float(accel_mps2)
        self.name = "brisk" if accel_mps2 == ACCEL_BOUNDS_MPS2[1] else f"brisk:accel={accel_mps2:g}"

    def act(self, observations: np.ndarray, vehicle_ids: Sequence[str]) -> np.ndarray:
        return np.full(len(observations), np.nan)


def parse_settings_spec(controller: str, argument: str | None, known: Collection[str],
                        text: Collection[str] = ()) -> dict[str, Any]:
    """``"a=1,b=2.5"`` → ``{"a": 1.0, "b": 2.5}``: the settings part of a controller spec.

    The one parser of ``name=value,…`` settings (``plan:…``, ``anticipate:…``, ``glosa:…``):
    every name must be in ``known``; the values of names in ``text`` are kept as stripped strings,
    all others must be finite numbers. Empty parts (``"a=1,"``) are skipped. Checks that are
    particular to a controller (ranges) come after it, in the controller's own code.

    Raises
    ------
    ConfigError
        An unknown name, a value that is not a number, or one that is not finite; the message
        names the controller spec and the setting, and lists the known names.

    Examples
    --------
    >>> parse_settings_spec("plan", "suite=study, replan=1", {"suite", "replan"}, text={"suite"})
    {'suite': 'study', 'replan': 1.0}
    """
    values: dict[str, Any] = {}
    for part in (argument or "").split(","):
        if not part.strip():
            continue
        name, _, value = part.partition("=")
        name = name.strip()
        if name not in known:
            raise ConfigError(f"controller `{controller}:{argument}`: unknown setting `{name}`; known: "
                              f"{', '.join(sorted(known))}")
        if name in text:
            values[name] = value.strip()
            continue
        try:
            number = float(value)
        except ValueError as error:
            raise ConfigError(f"controller `{controller}:{argument}`: `{name}` must be a number, got `{value}`") from error
        if not math.isfinite(number):
            raise ConfigError(f"controller `{controller}:{argument}`: `{name}` must be finite, got `{value}`")
        values[name] = number
    return values


Factory = Callable[[str | None], Controller]
_REGISTRY: dict[str, Factory] = {}


def register_controller(name: str, factory: Factory, *, replace: bool = False) -> None:
    """Register a controller factory under ``name``.

    ``get_controller("name:ARG")`` calls ``factory("ARG")``; ``get_controller("name")`` calls
    ``factory(None)``.

    Raises
    ------
    ConfigError
        ``name`` is taken (and ``replace`` is false) or contains ``:``.
    """
    if ":" in name or not name:
        raise ConfigError(f"controller name must be non-empty without `:`, got `{name}`")
    if name in _REGISTRY and not replace:
        raise ConfigError(f"controller `{name}` is already registered")
    _REGISTRY[name] = factory


def available_controllers() -> list[str]:
    """Registered controller names (prefixes)."""
    return sorted(_REGISTRY)


def get_controller(spec: str | Controller) -> Controller:
    """A controller from its name (``human``, ``glosa``, ``random:7``, ``policy:PATH``) or itself.

    Raises
    ------
    ConfigError
        Unknown name; the message lists the registered ones.

    Examples
    --------
    >>> get_controller("human").needs_observations
    False
    >>> get_controller("constant:0.5").act(np.zeros((2, OBSERVATION_SIZE), np.float32), ["a", "b"])
    array([0.5, 0.5])
    """
    if isinstance(spec, Controller):
        return spec
    name, _, argument = str(spec).partition(":")
    if name not in _REGISTRY:
        raise ConfigError(f"unknown controller `{spec}`; available: {', '.join(available_controllers())}")
    return _REGISTRY[name](argument or None)


def _constant(argument: str | None) -> Controller:
    if argument is None:
        raise ConfigError("controller `constant` needs an acceleration: `constant:0.5`")
    try:
        return ConstantController(float(argument))
    except ValueError as error:
        raise ConfigError(f"controller `constant:{argument}`: not a number") from error


def _random(argument: str | None) -> Controller:
    try:
        return RandomController(int(argument) if argument else None)
    except ValueError as error:
        raise ConfigError(f"controller `random:{argument}`: seed must be an integer") from error


def _glosa(argument: str | None) -> Controller:
    options = parse_settings_spec("glosa", argument, set(GlosaController.OPTIONS) | GlosaController.LOCAL)
    for key, value in options.items():
        if value < 0.0:
            raise ConfigError(f"controller `glosa:{argument}`: `{key}` must be finite and ≥ 0, got {value}")
    return GlosaController(options)


def _brisk(argument: str | None) -> Controller:
    options = parse_settings_spec("brisk", argument, {"accel"})
    return BriskController(options.get("accel", ACCEL_BOUNDS_MPS2[1]))


register_controller("human", lambda argument: HumanController())
register_controller("glosa", _glosa)
register_controller("random", _random)
register_controller("constant", _constant)
register_controller("brisk", _brisk)


def _plan(argument: str | None) -> Controller:
    from ecorust.control.plan import PlanController, parse_plan

    return PlanController(parse_plan(argument))


def _anticipate(argument: str | None) -> Controller:
    from ecorust.rl.teacher import AnticipationController, parse_settings

    return AnticipationController(parse_settings(argument))


def _policy(argument: str | None) -> Controller:
    from ecorust.rl.controller import policy_controller

    return policy_controller(argument)


register_controller("plan", _plan)
register_controller("anticipate", _anticipate)
register_controller("policy", _policy)
