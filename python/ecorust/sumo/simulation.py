"""A libsumo simulation of one scenario with a controller: the low-level stepping API.

:class:`Simulation` is what :func:`ecorust.sumo.run` and the RL environment drive::

    simulation = Simulation(scenario, "random")
    simulation.reset(seed=0)
    while not simulation.done:
        observation = simulation.observations()          # controlled vehicles only
        actions = controller.act(observation.values, observation.vehicle_ids)
        simulation.step(actions)                          # aligned with observation rows
    result = simulation.finish()                          # trajectories + metrics
    simulation.close()                                    # removes the temp directory

Costs per step are kept low: libsumo's vehicle ids and lane ids, then speed, lane position and
signals of the vehicles on the modeled approaches, are read in bulk (``map`` over libsumo's
getters: cheaper than a context subscription, which SUMO fills every step and libsumo converts
into one dictionary per vehicle); one call into the compiled kernel
(``ecorust._core.ObservationKernel``) turns them into the state arrays and the observations, a
second one the accelerations into target speeds (their numpy reference, the test oracle
``tests/unit/sumo/reference_simulation.py`` with :class:`ObservationBuilder`, gives
bit-identical results);
trajectories are not collected in Python at all but written by SUMO itself (FCD output as
Parquet, read once at the end). With a controller that needs no observations (``human``,
``glosa``) the whole run is one ``simulationStep`` call.

libsumo allows one simulation per process: a second live :class:`Simulation` in the same
process raises :class:`SimulationError`; run simulations in parallel with processes.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ecorust.control import ACCEL_BOUNDS_MPS2, Controller, get_controller
from ecorust.control.observation import ROLE_APPROACH, ROLE_EXIT, SignalTimer, StepArrays
from ecorust.exceptions import ConfigError, SimulationError
from ecorust.sumo.backlog import BACKLOG_FLAG_SHARE, backlog_by_leg, backlog_metrics
from ecorust.sumo.demand import TURN_CODES, Demand, generate_demand, write_routes
from ecorust.sumo.network import NetworkInfo, build_network, read_network
from ecorust.sumo.scenario import Scenario
from ecorust.sumo.signal import write_program
from ecorust.sumo.workdir import make_workdir

__all__ = ["Simulation", "Observations", "RawOutputs"]

logger = logging.getLogger(__name__)

# TraCI variable ids (stable across SUMO versions).
_VAR_SPEED = 0x40
_VAR_LANE_ID = 0x51
_VAR_LANEPOSITION = 0x56
_VAR_SIGNALS = 0x5B
_VAR_ACCELERATION = 0x72
_VAR_SLOPE = 0x36
_CMD_GET_VEHICLE_VARIABLE = 0xA4
_LCA_LEFT, _LCA_RIGHT = 2, 4
#: LC2013 state bits: a wish the route needs; blocked by the follower on the left / right lane.
_LCA_STRATEGIC, _LCA_BLOCKED_BY_LEFT_FOLLOWER, _LCA_BLOCKED_BY_RIGHT_FOLLOWER = 8, 1 << 10, 1 << 12
#: Speed mode of controlled vehicles: safe speed, right of way and red lights stay on; the
#: vehicle type's own accel/decel limits are off so the controller's comfort bounds apply. Under
#: IDM the safe speed itself accelerates no faster than the type's ``accel``, which
#: :attr:`Scenario.lift_accel_limit` raises while a vehicle is commanded.
_CONTROLLED_SPEED_MODE = 0b11001
_ACTIVE: list[Simulation] = []


def _libsumo():
    import contextlib
    import io
    import sys

    if "libsumo" in sys.modules:
        return sys.modules["libsumo"]
    # libsumo prints a pyarrow-version notice on import: SUMO writes its Parquet outputs with its
    # own Arrow build and ecorust reads them with Polars, so the notice does not apply; keep it
    # off stdout (CLI output, doctests) and in the log.
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured):
            import libsumo
    except ImportError as error:  # pragma: no cover - environment problem
        raise SimulationError(
            f"cannot import libsumo ({error}); install `libsumo` and the Debian packages "
            "libgl1 libx11-6 libxext6 libxrender1"
        ) from error
    if captured.getvalue().strip():
        logger.debug("libsumo import: %s", captured.getvalue().strip())
    return libsumo


@dataclass
class Observations:
    """Observations of the controlled vehicles at one step.

    Attributes
    ----------
    vehicle_ids
        SUMO ids, one per row.
    values
        ``(n, OBSERVATION_SIZE)`` float32 (see :mod:`ecorust.control.observation`).
    speed_mps, speed_limit_mps
        Current speed and lane speed limit (m/s).
    role
        0 approaching, 1 in the junction, 2 leaving.
    vehicle_class, fuel, model_year
        Vehicle attributes (for per-step emission rewards).
    """

    vehicle_ids: list[str]
    values: np.ndarray
    speed_mps: np.ndarray
    speed_limit_mps: np.ndarray
    role: np.ndarray
    vehicle_class: np.ndarray
    fuel: np.ndarray
    model_year: np.ndarray

    def __len__(self) -> int:
        return len(self.vehicle_ids)


@dataclass
class RawOutputs:
    """Files and counters of a finished SUMO run (read by :mod:`ecorust.sumo.metrics`)."""

    fcd: pl.DataFrame
    tripinfo: pl.DataFrame
    ssm_file: Path | None
    counters: dict[str, int]
    end_s: float


def _acceleration_values(accelerations: np.ndarray | Mapping[str, float], ids: Sequence[str]) -> np.ndarray:
    """Accelerations in the order of ``ids`` (a mapping may omit vehicles: ``NaN``, left to SUMO)."""
    if isinstance(accelerations, Mapping):
        return np.array([accelerations.get(vehicle_id, np.nan) for vehicle_id in ids], dtype=np.float64)
    values = np.asarray(accelerations, dtype=np.float64).reshape(-1)
    if len(values) != len(ids):
        raise ConfigError(f"got {len(values)} accelerations for {len(ids)} controlled vehicles")
    return values


class Simulation:
    """One scenario in libsumo, stepped from Python.

    Parameters
    ----------
    scenario
        What to simulate.
    controller
        Controller or its name (``human``, ``glosa``, ``random``, ``policy:PATH``).
    safety
        Give every vehicle SUMO's ``ssm`` device (TTC, DRAC, PET; detection range 30 m). Costly:
        it multiplies SUMO's step time by about 5.
    accel_bounds_mps2
        Comfort bounds applied to commanded accelerations.
    workdir
        Folder for SUMO's files; default a fresh temporary directory, removed by :meth:`close`.
    record
        Have SUMO write the trajectories (FCD) and trip info that :meth:`finish` turns into a
        :class:`~ecorust.sumo.metrics.SimulationResult`. ``False`` skips them (RL training,
        where only observations and rewards are needed): about a third less SUMO time;
        :meth:`finish` is then unavailable.
    """

    def __init__(
        self,
        scenario: Scenario,
        controller: str | Controller = "human",
        *,
        safety: bool = False,
        accel_bounds_mps2: tuple[float, float] = ACCEL_BOUNDS_MPS2,
        workdir: str | Path | None = None,
        record: bool = True,
    ):
        self.scenario = scenario
        self.record = bool(record)
        self.controller = get_controller(controller)
        self.safety = safety
        low, high = accel_bounds_mps2
        if not low < 0 < high:
            raise ConfigError(f"accel_bounds_mps2 must be (negative, positive), got {accel_bounds_mps2}")
        self.accel_bounds_mps2 = (float(low), float(high))
        self._own_dir = workdir is None
        self.directory = make_workdir(self) if workdir is None else Path(workdir)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.info: NetworkInfo | None = None
        self._additional: Path | None = None
        self.demand: Demand | None = None
        self.seed: int | None = None
        self._running = False
        self._step = 0
        self._run_dir: Path | None = None
        self._runs = 0
        self._kernel: Any = None
        self._observed: tuple | None = None
        #: CPU seconds spent inside SUMO's ``simulationStep`` since :meth:`reset` (diagnostics).
        self.sumo_cpu_s = 0.0

    # ------------------------------------------------------------------ set-up
    def _prepare_network(self) -> NetworkInfo:
        if self.info is not None:
            return self.info
        scenario = self.scenario
        try:
            if scenario.net_file is not None:
                info = read_network(scenario.net_file)
            else:
                info = build_network(scenario.legs, self.directory / "network")
        except SimulationError as error:
            raise SimulationError(str(error), scenario_key=scenario.key) from error
        if scenario.signal is not None:
            (self.directory / "network").mkdir(parents=True, exist_ok=True)  # prebuilt networks have no folder yet
            self._additional = write_program(scenario.signal, info, self.directory / "network" / "tls.add.xml")
        self.info = info
        self._lane_tables(info)
        return info

    def _lane_tables(self, info: NetworkInfo) -> None:
        """Per modeled lane: code, index, count, role, leg, distance-to-stop tail."""
        self._lane: dict[str, tuple[int, int, int, int, int, float, float]] = {}
        self._legs = {leg: code for code, leg in enumerate(sorted(set(info.legs) | set(info.approach_edges)))}
        edges: list[tuple[str, int, str, float]] = []
        for leg, chain in info.approach_edges.items():
            total = sum(info.edge_length_m[edge] for edge in chain)
            before = 0.0
            for edge in chain:
                edges.append((edge, ROLE_APPROACH, leg, total - before))
                before += info.edge_length_m[edge]
        for leg, edge in info.exit_edges.items():
            edges.append((edge, ROLE_EXIT, leg, 0.0))
        self._edge_codes: dict[str, int] = {}
        for code, (edge, role, leg, tail) in enumerate(edges):
            self._edge_codes[edge] = code
            lanes = info.edge_lanes[edge]
            for index in range(lanes):
                self._lane[f"{edge}_{index}"] = (
                    code * 16 + index, index, lanes, role, self._legs[leg], tail, info.edge_speed_mps[edge]
                )
        self._next_edge_code = len(edges)
        lane_ints = np.array([entry[:4] for entry in self._lane.values()], dtype=np.int64).reshape(-1, 4)
        lane_floats = np.array([entry[5:7] for entry in self._lane.values()], dtype=np.float64).reshape(-1, 2)
        # Signal link of (approach edge, lane, destination leg), with a per-(edge, destination) fallback.
        legs_count = len(self._legs)
        self._link_table = np.full((max(1, self._next_edge_code), 16, legs_count), -1, dtype=np.int64)
        fallback: dict[tuple[int, int], int] = {}
        for connection in info.connections:
            code = self._edge_codes.get(connection.from_edge)
            if code is None or not connection.to_edge.startswith("TL2"):
                continue
            to_leg = self._legs.get(connection.to_edge[3:])
            if to_leg is None:
                continue
            self._link_table[code, connection.from_lane, to_leg] = connection.link_index
            fallback.setdefault((code, to_leg), connection.link_index)
        for (code, to_leg), link in fallback.items():
            column = self._link_table[code, :, to_leg]
            column[column < 0] = link
        # Earlier edges of a split approach use the links of the last edge.
        for leg, chain in info.approach_edges.items():
            last = self._edge_codes[chain[-1]]
            for edge in chain[:-1]:
                code = self._edge_codes[edge]
                for to_leg in range(legs_count):
                    links = self._link_table[last, :, to_leg]
                    if (links >= 0).any():
                        self._link_table[code, :, to_leg] = links[links >= 0][0]
        from ecorust._core import ObservationKernel

        self._kernel = ObservationKernel(
            list(self._lane), lane_ints, lane_floats, self._next_edge_code, self._link_table
        )

    # ------------------------------------------------------------------ life cycle
    def reset(self, seed: int) -> None:
        """Start a fresh run with ``seed`` (new demand draw; same seed ⇒ same run).

        Raises
        ------
        SimulationError
            SUMO failed to start, or another simulation is live in this process.
        """
        if self._running:
            self._shutdown()
        if _ACTIVE and _ACTIVE[0] is not self:
            raise SimulationError(
                "libsumo runs one simulation per process; finish the other one first", scenario_key=self.scenario.key
            )
        info = self._prepare_network()
        scenario = self.scenario
        self.seed = int(seed)
        self._runs += 1
        run_dir = self.directory / f"run-{self._runs}"
        if run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True)
        self._run_dir = run_dir
        self.demand = generate_demand(scenario, info, self.seed)
        routes = write_routes(self.demand, run_dir / "routes.rou.xml", glosa=self.controller.sumo_device == "glosa")
        vehicles = self.demand.vehicles
        self._eco = vehicles["eco"].to_numpy()
        self._turn = vehicles["turn"].replace_strict(TURN_CODES, return_dtype=pl.Int64).to_numpy() if vehicles.height else np.zeros(0, np.int64)
        self._destination = vehicles["destination"].replace_strict(self._legs, return_dtype=pl.Int64).to_numpy() if vehicles.height else np.zeros(0, np.int64)
        self._length = vehicles["length_m"].to_numpy()
        self._class = vehicles["vehicle_class"].to_numpy()
        self._fuel = vehicles["fuel"].to_numpy()
        self._year = vehicles["model_year"].to_numpy()
        self._origin_speed = vehicles["speed_limit_mps"].to_numpy()
        self._index_of = {vehicle_id: index for index, vehicle_id in enumerate(vehicles["vehicle_id"].to_list())}
        lengths = {leg: info.approach_length_m(leg) for leg in info.approach_edges}
        self._origin_length = np.array([lengths.get(leg, 0.0) for leg in vehicles["origin"].to_list()], dtype=np.float64)
        command = self._command(info, routes, run_dir)
        libsumo = _libsumo()
        self._sumo = libsumo
        try:
            libsumo.start(command)
        except libsumo.TraCIException as error:
            raise SimulationError(f"SUMO failed to start: {error}", scenario_key=scenario.key, sim_time_s=0.0) from error
        self._running = True
        _ACTIVE[:] = [self]
        self._step = 0
        self.sumo_cpu_s = 0.0
        self._speed_set: set[str] = set()
        # Vehicle type ``accel`` (m/s²) of each commanded vehicle whose limit was lifted
        # (:attr:`Scenario.lift_accel_limit`), restored when it is released.
        self._own_accel: dict[str, float] = {}
        self._last: list[str] | None = None
        self._timer = self._read_timer(libsumo)
        if self.controller.sumo_device == "glosa" and not getattr(self.controller, "ghosts", False):
            # SUMO's GLOSA device advises at every signal it approaches, the ghost neighbours'
            # included (MSDevice_GLOSA: range = min(the vehicle's, the light's
            # ``device.glosa.range`` parameter)). The comparison is eco-driving at the
            # control-active intersection, as ``plan`` and the policies do, so the ghosts' lights
            # get range 0 unless the spec says ``glosa:ghosts=1``.
            for light in libsumo.trafficlight.getIDList():
                if light != "TL":
                    libsumo.trafficlight.setParameter(light, "device.glosa.range", "0")
        timer = self._timer
        self._kernel.set_run(
            self._index_of, np.asarray(self._eco, dtype=bool), np.asarray(self._turn, dtype=np.int64),
            np.asarray(self._destination, dtype=np.int64), np.asarray(self._length, dtype=np.float64),
            np.asarray(self._origin_speed, dtype=np.float64), self._origin_length,
            np.asarray(timer.codes, dtype=np.int8), timer.time_left, timer.to_green_1, timer.to_green_2,
            np.asarray(timer.green_share, dtype=np.float64), float(timer.cycle_s), float(timer.resolution_s),
            int(timer.grid_size), float(scenario.penetration),
        )
        self._observed = None
        # libsumo's own functions, not their Python wrappers (one Python call less each).
        raw = getattr(libsumo, "_libsumo", None)
        vehicle = libsumo.vehicle
        self._set_speed = getattr(raw, "vehicle_setSpeed", vehicle.setSpeed)
        self._getters = tuple(
            getattr(raw, f"vehicle_{name}", getattr(vehicle, name))
            for name in ("getIDList", "getLaneID", "getSpeed", "getLanePosition", "getSignals")
        )
        self.controller.reset(self.seed, {"scenario": scenario, "network": info})

    def _command(self, info: NetworkInfo, routes: Path, run_dir: Path) -> list[str]:
        scenario = self.scenario
        command = [
            "sumo",
            "--net-file", str(info.net_file),
            "--route-files", str(routes),
            "--step-length", f"{scenario.step_s:g}",
            "--begin", "0",
            "--seed", str(self.seed),
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--time-to-teleport", "-1",
            "--collision.action", "warn",
        ]
        if self.record:
            command += [
                "--fcd-output", str(run_dir / "fcd.parquet"),
                "--fcd-output.acceleration", "true",
                "--fcd-output.attributes", "id,speed,acceleration,lane,pos,slope",
                "--device.fcd.begin", f"{scenario.warmup_s:g}",
                "--tripinfo-output", str(run_dir / "tripinfo.parquet"),
                "--tripinfo-output.write-undeparted", "true",
                "--tripinfo-output.write-unfinished", "true",
            ]
        if self._additional is not None:
            command += ["--additional-files", str(self._additional)]
        if self.safety:
            command += [
                "--device.ssm.probability", "1",
                "--device.ssm.deterministic", "true",
                "--device.ssm.measures", "TTC DRAC PET",
                "--device.ssm.trajectories", "false",
                "--device.ssm.file", str(run_dir / "ssm.xml"),
                # 30 m covers a 3 s TTC at the closing speeds of an urban approach (≤ 10 m/s);
                # the default 50 m costs about twice the time (SSM is ~5–9× SUMO's own step).
                "--device.ssm.range", "30",
            ]
        if self.controller.sumo_device == "glosa":
            reach = max(info.approach_length_m(leg) for leg in info.approach_edges) + 10.0
            # Never --device.glosa.use-queue: it segfaults in SUMO 1.28.
            command += ["--device.glosa.range", f"{reach:.1f}"]
            command += self.controller.sumo_options()
        return command

    def _read_timer(self, libsumo) -> SignalTimer:
        program = libsumo.trafficlight.getProgram("TL")
        logics = [logic for logic in libsumo.trafficlight.getAllProgramLogics("TL") if logic.programID == program]
        phases = [(float(phase.duration), str(phase.state)) for phase in logics[0].phases] if logics else []
        self._phase_starts = np.cumsum([0.0] + [duration for duration, _ in phases[:-1]]) if phases else np.zeros(1)
        self._phase_durations = np.array([duration for duration, _ in phases]) if phases else np.zeros(1)
        return SignalTimer(phases, self.scenario.step_s)

    # ------------------------------------------------------------------ stepping
    @property
    def running(self) -> bool:
        """Whether SUMO is live."""
        return self._running

    @property
    def step_index(self) -> int:
        """Steps simulated since :meth:`reset`."""
        return self._step

    @property
    def time_s(self) -> float:
        """Simulation time (s)."""
        return self._step * self.scenario.step_s

    @property
    def total_steps(self) -> int:
        """Warm-up plus horizon steps."""
        return self.scenario.warmup_steps + self.scenario.horizon_steps

    @property
    def done(self) -> bool:
        """Whether the horizon is reached."""
        return self._step >= self.total_steps

    def _require_running(self) -> None:
        if not self._running:
            raise SimulationError("the simulation is not running: call reset(seed) first", scenario_key=self.scenario.key)

    def cycle_position_s(self) -> float:
        """Position in the signal cycle of ``TL`` (s)."""
        libsumo = self._sumo if self._running else _libsumo()
        phase = libsumo.trafficlight.getPhase("TL")
        remaining = libsumo.trafficlight.getNextSwitch("TL") - libsumo.simulation.getTime()
        if phase >= len(self._phase_durations):
            return 0.0
        return float(self._phase_starts[phase] + self._phase_durations[phase] - remaining)

    def _current(self) -> tuple:
        """This step's kernel output (computed once per step; see :meth:`step_arrays`).

        State reading: libsumo's vehicle ids (sorted by id, as a subscription's results are)
        and lane ids; the kernel keeps those on the modeled approaches; their speed, lane
        position and signals follow, one getter call each. This costs less than a context
        subscription, which SUMO fills on every step (≈ 50–80 µs here) and which libsumo then
        converts into a dictionary per vehicle (≈ 1 µs each, whatever the variables).
        """
        if self._observed is None:
            kernel = self._kernel
            if self._step == 0:  # nothing is inserted before the first step
                kernel.select([], [])
                self._observed = kernel.observe([], [], [], 0.0)
                return self._observed
            get_ids, get_lane, get_speed, get_position, get_signals = self._getters
            ids = get_ids()
            kept = kernel.select(ids, list(map(get_lane, ids)))
            self._observed = kernel.observe(
                list(map(get_speed, kept)), list(map(get_position, kept)), list(map(get_signals, kept)),
                self.cycle_position_s(),
            )
        return self._observed

    def follower(self, vehicle_id: str, distance_m: float) -> tuple[str, float]:
        """SUMO's follower of ``vehicle_id`` within ``distance_m`` (searched upstream across edges and
        junctions) and its gap: the follower's front to this vehicle's rear, less the follower's minGap;
        ``("", -1.0)`` when there is none."""
        self._require_running()
        return self._sumo.vehicle.getFollower(vehicle_id, distance_m)

    def step_arrays(self) -> StepArrays:
        """State of every vehicle on the modeled approaches now (read once per step, then cached)."""
        self._require_running()
        return self._read_state()

    def _read_state(self) -> StepArrays:
        """:meth:`step_arrays` from the kernel's output of this step."""
        ids, ints, floats = self._current()[:3]
        # Fresh arrays on every call, as the caller may modify them.
        ints, floats = ints.copy(), floats.copy()
        return StepArrays(
            vehicle_ids=list(ids),
            index=ints[0],
            speed_mps=floats[0],
            position_m=floats[1],
            length_m=floats[2],
            lane_key=ints[1],
            lane_index=ints[2],
            lane_count=ints[3],
            role=ints[4],
            distance_to_stop_m=floats[3],
            signals=ints[5],
            speed_limit_mps=floats[4],
        )

    def observations(self) -> Observations:
        """Observations of the controlled vehicles now (eco-driving vehicles on the modeled approaches).

        Raises
        ------
        SimulationError
            Not running, or the controller needs no observations (no subscription was made).
        """
        self._require_running()
        if not self.controller.needs_observations:
            raise SimulationError(
                f"controller `{self.controller.name}` takes no observations", scenario_key=self.scenario.key
            )
        return self._read_observations()

    def _read_observations(self) -> Observations:
        """:meth:`observations` from the kernel's output of this step."""
        _, ints, floats, controlled, ids, values = self._current()
        index = ints[0][controlled]
        self._last = ids
        # Fresh objects on every call (the cached step stays intact if the caller edits them).
        return Observations(
            vehicle_ids=list(ids),
            values=values.copy(),
            speed_mps=floats[0][controlled],
            speed_limit_mps=floats[4][controlled],
            role=ints[4][controlled],
            vehicle_class=self._class[index],
            fuel=self._fuel[index],
            model_year=self._year[index],
        )

    def _apply(self, accelerations: np.ndarray | Mapping[str, float]) -> None:
        """Command the vehicles of the last :meth:`observations`: target speed or release to SUMO.

        Target speed ``clip(v + clip(a, low, high)·dt, 0, limit)``. Hierarchical rule: where
        SUMO's lane-change model wants a change, it drives the vehicle this step. LC2013 shows a
        lane-change wish with the blinker (SUMO sets it from the model's own state), so the
        signal bits find the candidates without a call per vehicle; only a blinker toward the
        vehicle's own turn is ambiguous (it may be the turn signal near the junction) and is
        resolved with ``getLaneChangeState``. A vehicle with no finite acceleration is released.
        With :attr:`Scenario.yield_to_lane_changes` (default), so are the controlled vehicles that
        block the strategic lane change of a vehicle released for its wish, from the target lane,
        for this step.
        """
        if self._last is None:
            raise SimulationError("step(actions) needs observations() first in this step", scenario_key=self.scenario.key)
        ids = self._last
        values = _acceleration_values(accelerations, ids)
        low, high = self.accel_bounds_mps2
        commanded, targets, released, ambiguous = self._kernel.commands(values, low, high, self.scenario.step_s)
        vehicle = self._sumo.vehicle
        for vehicle_id, direction, target in ambiguous:
            if vehicle.getLaneChangeState(vehicle_id, direction)[0] & (_LCA_LEFT if direction == 1 else _LCA_RIGHT):
                released.append(vehicle_id)
            else:
                commanded.append(vehicle_id)
                targets.append(target)
        if released and self.scenario.yield_to_lane_changes:
            # The vehicles released for a lane-change wish (those with an acceleration).
            acting = {ids[k] for k in np.flatnonzero(np.isfinite(values))}
            changers = [vehicle_id for vehicle_id in released if vehicle_id in acting]
            yielding = self._blocking_followers(changers, set(commanded)) if changers else []
            if yielding:
                keep = [k for k, vehicle_id in enumerate(commanded) if vehicle_id not in yielding]
                released.extend(yielding)
                commanded, targets = [commanded[k] for k in keep], [targets[k] for k in keep]
        speed_set = self._speed_set
        if speed_set:
            # A vehicle that left the modeled approaches (or stopped being observed) returns to
            # its car-following model: SUMO keeps a set speed until it is reset.
            gone = speed_set.difference(ids)
            if gone:
                self._release(gone)
            for vehicle_id in released:
                if vehicle_id in speed_set:
                    vehicle.setSpeed(vehicle_id, -1.0)
                    vehicle.setSpeedMode(vehicle_id, 31)
                    self._restore_accel(vehicle_id)
                    speed_set.discard(vehicle_id)
        # Per vehicle the speed mode is set before its speed; the order across vehicles does not
        # matter (each call changes only its own vehicle).
        if not speed_set.issuperset(commanded):
            new = [vehicle_id for vehicle_id in commanded if vehicle_id not in speed_set]
            set_speed_mode = vehicle.setSpeedMode
            for vehicle_id in new:
                set_speed_mode(vehicle_id, _CONTROLLED_SPEED_MODE)
            if self.scenario.lift_accel_limit:
                # SUMO's safe speed (speed-mode bit 0) is the car-following model's next speed; under
                # IDM that never accelerates faster than the type's ``accel`` (0.745 m/s² for the
                # calibrated cars), so a commanded acceleration above it would not be executed.
                own, set_accel = self._own_accel, vehicle.setAccel
                for vehicle_id in new:
                    accel = vehicle.getAccel(vehicle_id)
                    if accel < high:
                        own[vehicle_id] = accel
                        set_accel(vehicle_id, high)
            speed_set.update(new)
        for _ in map(self._set_speed, commanded, targets):
            pass

    def _blocking_followers(self, changers: list[str], controlled: set[str]) -> list[str]:
        """The ``controlled`` vehicles that block a strategic lane change of one of ``changers``
        from its target lane (SUMO's blocking followers there), in order, once each."""
        vehicle = self._sumo.vehicle
        found: list[str] = []
        sides = ((1, _LCA_LEFT, _LCA_BLOCKED_BY_LEFT_FOLLOWER, vehicle.getLeftFollowers),
                 (-1, _LCA_RIGHT, _LCA_BLOCKED_BY_RIGHT_FOLLOWER, vehicle.getRightFollowers))
        for vehicle_id in changers:
            for direction, wish, blocked, followers in sides:
                state = vehicle.getLaneChangeState(vehicle_id, direction)[0]
                if state & wish and state & _LCA_STRATEGIC and state & blocked:
                    found.extend(f for f, _ in followers(vehicle_id, True) if f in controlled and f not in found)
        return found

    def _release(self, vehicle_ids: set[str]) -> None:
        """Hand vehicles back to SUMO's car-following model (those still in the simulation)."""
        vehicle = self._sumo.vehicle
        for vehicle_id in list(vehicle_ids):
            try:
                vehicle.setSpeed(vehicle_id, -1.0)
                vehicle.setSpeedMode(vehicle_id, 31)
                self._restore_accel(vehicle_id)
            except self._sumo.TraCIException:
                self._own_accel.pop(vehicle_id, None)  # arrived
            self._speed_set.discard(vehicle_id)

    def _retune_idm(self, accel: float) -> None:
        """:attr:`Controller.idm_accel_mps2`: the observed vehicles of this step get IDM ``accel``;
        those no longer observed get their own back (vehicles that left the network are skipped)."""
        observed = self._last or ()
        own = self._own_accel
        vehicle = self._sumo.vehicle
        for vehicle_id in own.keys() - set(observed):
            try:
                self._restore_accel(vehicle_id)
            except self._sumo.TraCIException:
                pass  # arrived (its entry is gone with the pop)
        for vehicle_id in observed:
            if vehicle_id not in own:
                own[vehicle_id] = vehicle.getAccel(vehicle_id)
                vehicle.setAccel(vehicle_id, accel)

    def _restore_accel(self, vehicle_id: str) -> None:
        """Give a released vehicle its own type ``accel`` back (where it was lifted)."""
        accel = self._own_accel.pop(vehicle_id, None)
        if accel is not None:
            self._sumo.vehicle.setAccel(vehicle_id, accel)

    def step(self, accelerations: np.ndarray | Mapping[str, float] | None = None) -> None:
        """Apply accelerations (m/s²) to the vehicles of the last :meth:`observations` and advance one step.

        Parameters
        ----------
        accelerations
            Array aligned with the last observations' rows, or a mapping vehicle id →
            acceleration; ``NaN`` or missing = leave to SUMO; ``None`` = no control this step.

        Raises
        ------
        SimulationError
            SUMO failed (with scenario key and time).
        """
        self._require_running()
        libsumo = self._sumo
        try:
            if self.controller.idm_accel_mps2 is not None:
                self._retune_idm(self.controller.idm_accel_mps2)
            if accelerations is not None:
                self._apply(accelerations)
            elif self._speed_set:
                self._release(set(self._speed_set))
            started = time.process_time()
            libsumo.simulationStep()
            self.sumo_cpu_s += time.process_time() - started
        except libsumo.TraCIException as error:
            raise SimulationError(f"SUMO step failed: {error}", scenario_key=self.scenario.key, sim_time_s=self.time_s) from error
        self._step += 1
        self._last = None
        self._observed = None

    def advance(self, steps: int | None = None) -> None:
        """Advance ``steps`` (default: to the end of the horizon) with no control, in one SUMO call."""
        self._require_running()
        libsumo = _libsumo()
        target = self.total_steps if steps is None else min(self.total_steps, self._step + int(steps))
        try:
            started = time.process_time()
            libsumo.simulationStep(target * self.scenario.step_s)
            self.sumo_cpu_s += time.process_time() - started
        except libsumo.TraCIException as error:
            raise SimulationError(f"SUMO step failed: {error}", scenario_key=self.scenario.key, sim_time_s=self.time_s) from error
        self._step = target
        self._observed = None

    # ------------------------------------------------------------------ results
    def _shutdown(self) -> dict[str, int]:
        libsumo = _libsumo()
        counters = {}
        if self._running:
            try:
                counters = {
                    "vehicles_running": int(libsumo.vehicle.getIDCount()),
                    "vehicles_pending": len(libsumo.simulation.getPendingVehicles()),
                }
            finally:
                libsumo.close()
                self._running = False
                _ACTIVE.clear()
        return counters

    def finish_raw(self) -> RawOutputs:
        """Close SUMO and read its outputs (FCD, trip info, SSM file)."""
        self._require_running()
        if not self.record:
            raise SimulationError("this simulation was created with record=False: no outputs to read", scenario_key=self.scenario.key)
        end = self.time_s
        counters = self._shutdown()
        if self._run_dir is None:
            raise SimulationError("the simulation has no run directory: call reset() first", scenario_key=self.scenario.key)
        fcd_path = self._run_dir / "fcd.parquet"
        trip_path = self._run_dir / "tripinfo.parquet"
        fcd = pl.read_parquet(fcd_path) if fcd_path.exists() and fcd_path.stat().st_size > 0 else pl.DataFrame()
        tripinfo = pl.read_parquet(trip_path) if trip_path.exists() and trip_path.stat().st_size > 0 else pl.DataFrame()
        ssm = self._run_dir / "ssm.xml"
        return RawOutputs(fcd=fcd, tripinfo=tripinfo, ssm_file=ssm if ssm.exists() else None, counters=counters, end_s=end)

    def finish(self, conditions: pl.DataFrame | None = None, suite: Any = "neuralmoves", score_emissions: bool = True):
        """Close SUMO and compute the :class:`~ecorust.sumo.runner.SimulationResult`."""
        from ecorust.sumo.metrics import build_result

        raw = self.finish_raw()
        if self.info is None or self.demand is None or self.seed is None:
            raise SimulationError("the simulation was never reset: call reset(seed) first", scenario_key=self.scenario.key)
        result = build_result(
            self.scenario, self.info, self.demand, raw, self.controller, self.seed,
            conditions=conditions, suite=suite, score_emissions=score_emissions,
        )
        return _with_backlog(result, self.scenario.warmup_s, raw.end_s)

    def close(self) -> None:
        """Stop SUMO if it runs and remove the temporary directory."""
        self._shutdown()
        if self._own_dir and self.directory.exists():
            shutil.rmtree(self.directory, ignore_errors=True)

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort clean-up
        try:
            if self._own_dir and self.directory.exists() and not self._running:
                shutil.rmtree(self.directory, ignore_errors=True)
        except Exception:
            pass


def _with_backlog(result, warmup_s: float, end_s: float):
    """Add the insertion-backlog measures and flag (:mod:`ecorust.sumo.backlog`) to a result."""
    result.metrics.update(backlog_metrics(result.vehicles, warmup_s, end_s))
    if result.approaches.height and "leg" in result.approaches.columns:
        per_leg = backlog_by_leg(result.vehicles, warmup_s, end_s).select(
            "leg", "vehicles_demanded", "vehicles_never_inserted", "backlog_share"
        )
        columns = [column for column in per_leg.columns if column == "leg" or column not in result.approaches.columns]
        result.approaches = result.approaches.join(per_leg.select(columns), on="leg", how="left")
    if result.metrics["backlog_flagged"]:
        logger.warning(
            "run `%s` seed %s: %d of %d vehicles demanded were never inserted (%.1f %% > %.0f %%): flagged",
            result.scenario_key, result.seed, int(result.metrics["vehicles_never_inserted"]),
            int(result.metrics["vehicles_demanded"]), 100 * result.metrics["backlog_share"], 100 * BACKLOG_FLAG_SHARE,
        )
    return result
