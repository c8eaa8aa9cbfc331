"""Simulation throughput: vehicle-steps per second of ecorust's SUMO loop against two baselines.

Workload: a 4-way intersection, 2 lanes per approach, 600 veh/h per approach, ghost neighbours,
900 s at 0.5 s steps (1800 steps), seed 0. Modes, all on the same network and demand:

- ``sumo (no Python, no outputs)``: libsumo, one ``simulationStep(end)`` call, no output files
  — SUMO's own speed, the reference of the ``vs SUMO`` column;
- ``sumo + outputs``: the same with the FCD and trip-info outputs that ``human`` writes;
- ``human`` / ``glosa``: :class:`ecorust.sumo.Simulation` with no Python per step (SUMO writes
  the trajectories as Parquet FCD and trip info), penetration 0 / 0.5;
- ``random (full observations + control)``: penetration 1.0, every step the observation of
  every controlled vehicle is built (:mod:`ecorust.control.observation`, through the compiled
  kernel) and a random acceleration, uniform in [0, 2] m/s² (SUMO's safe-speed rule brakes where
  needed, so the random walk does not gridlock the junction and SUMO's own work per vehicle-step
  stays comparable), is applied to each (lane-change hand-over checks included); once without
  outputs (``Simulation(record=False)``, meant for RL training; compare with ``sumo``) and once
  with FCD + trip info (compare with ``sumo + outputs``);
- ``floor``: no ecorust per step — the ``random`` run's own ``setSpeed``/``setSpeedMode`` calls,
  recorded, replayed step by step after the same state read (vehicle ids and lane ids, then
  speed, lane position and signals of the vehicles on the modeled lanes): the same simulation
  with nothing but the state read and the control calls, i.e. the least this loop can cost
  through libsumo's API; ``floor (subscription)`` reads the state through the ``TL`` context
  subscription instead (``Simulation``'s state read before the kernel);
- ``TraCI loop``: the same control loop over TraCI's socket the way the study's benchmark code
  (IntersectionZoo's ``TrafficState``) drives SUMO: a variable subscription per vehicle, one
  ``getAllSubscriptionResults`` per step, Python state per vehicle, per-lane sorting for leaders
  and followers, and one ``slowDown`` per controlled vehicle.

Vehicle-steps are counted from SUMO's FCD output (every vehicle on the network at every step);
runs without outputs take the count of the identical run with outputs (same seed and control:
checked), TraCI counts the vehicles it controls each step. Each mode runs ``--repeat`` times,
interleaved, and the table shows the fastest run (wall and CPU separately): on a shared machine
the minimum is the least disturbed measurement. CPU time is this process's plus, for TraCI, the
SUMO server's. Run: ``.venv/bin/python bench/simulation.py [--steps 1800] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import polars as pl
from ecorust.control import Controller
from ecorust.sumo import Leg, Scenario, Simulation, default_plan
from ecorust.sumo.simulation import _libsumo

#: Range of the benchmark's random accelerations (m/s²): SUMO's safe speed does the braking, so
#: the random walk neither gridlocks the junction nor changes SUMO's own work per vehicle-step.
LOW, HIGH = 0.0, 2.0


class RandomDrift(Controller):
    """Uniform random accelerations in [LOW, HIGH] m/s² for every controlled vehicle (seeded)."""

    name = "random-drift"

    def reset(self, seed, context=None):
        self.rng = np.random.default_rng(seed)

    def act(self, observations, vehicle_ids):
        return self.rng.uniform(LOW, HIGH, size=len(observations))


class Clock:
    """Wall and CPU time (own process and finished children) between start and stop."""

    def __enter__(self) -> Clock:
        self.wall = time.perf_counter()
        times = os.times()
        self.cpu = times.user + times.system + times.children_user + times.children_system
        return self

    def __exit__(self, *exc_info: object) -> None:
        times = os.times()
        self.cpu = times.user + times.system + times.children_user + times.children_system - self.cpu
        self.wall = time.perf_counter() - self.wall


def scenario(penetration: float, steps: int) -> Scenario:
    legs = tuple(Leg(name, 2, 2, 250.0, 13.9, inflow_vph_per_lane=300.0, signal_time_ratio=0.45) for name in "ABCD")
    return Scenario("bench-4way", legs, default_plan(legs), penetration=penetration, warmup_steps=0, horizon_steps=steps)


def vehicle_steps(simulation: Simulation) -> int:
    assert simulation._run_dir is not None
    return pl.scan_parquet(simulation._run_dir / "fcd.parquet").select(pl.len()).collect().item()


def sumo_command(simulation: Simulation, outputs: bool = False) -> list[str]:
    """The SUMO command of a prepared simulation's network, routes and program (no devices)."""
    assert simulation._run_dir is not None and simulation.info is not None
    command = [
        "sumo", "--net-file", str(simulation.info.net_file), "--route-files", str(simulation._run_dir / "routes.rou.xml"),
        "--step-length", "0.5", "--seed", "0", "--no-step-log", "true", "--no-warnings", "true", "--time-to-teleport", "-1",
        "--additional-files", str(simulation.directory / "network" / "tls.add.xml"),
    ]
    if outputs:  # the outputs Simulation(record=True) asks for
        run_dir = simulation._run_dir
        command += [
            "--fcd-output", str(run_dir / "bench-fcd.parquet"), "--fcd-output.acceleration", "true",
            "--fcd-output.attributes", "id,speed,acceleration,lane,pos,slope",
            "--tripinfo-output", str(run_dir / "bench-tripinfo.parquet"),
            "--tripinfo-output.write-undeparted", "true", "--tripinfo-output.write-unfinished", "true",
        ]
    return command


def run_sumo_only(steps: int, outputs: bool = False) -> tuple[Clock, int]:
    """libsumo alone: the network, routes and program of `human`, one ``simulationStep`` call.

    Vehicle-steps: from the FCD output with ``outputs``; 0 without (the caller takes the count
    of the identical run with outputs).
    """
    simulation = Simulation(scenario(0.0, steps), "human")
    simulation.reset(0)
    simulation.finish_raw()
    libsumo = _libsumo()
    libsumo.start(sumo_command(simulation, outputs))
    with Clock() as clock:
        libsumo.simulationStep(steps * 0.5)
    libsumo.close()
    assert simulation._run_dir is not None
    fcd = simulation._run_dir / "bench-fcd.parquet"
    count = pl.scan_parquet(fcd).select(pl.len()).collect().item() if outputs else 0
    simulation.close()
    return clock, count


def record_commands(steps: int) -> tuple[list[list[tuple[int, str, float]]], int]:
    """The libsumo control calls of the ``random`` run, per step, and its vehicle count.

    An untimed ``random p=1.0`` run with every ``setSpeed``/``setSpeedMode`` call recorded (and
    passed on, so the run is the benchmarked one). Returns the calls made before each
    ``simulationStep`` (kind 0 ``setSpeed``, 1 ``setSpeedMode``) and the sum over steps of the
    vehicles in the network, which the replay must reproduce.
    """
    simulation = Simulation(scenario(1.0, steps), RandomDrift(), record=False)
    simulation.reset(0)
    libsumo = simulation._sumo
    vehicle = libsumo.vehicle
    real_speed, real_mode, real_fast = vehicle.setSpeed, vehicle.setSpeedMode, simulation._set_speed
    current: list[tuple[int, str, float]] = []

    def speed(vehicle_id: str, value: float) -> None:
        current.append((0, vehicle_id, value))
        real_fast(vehicle_id, value)

    def mode(vehicle_id: str, value: int) -> None:
        current.append((1, vehicle_id, value))
        real_mode(vehicle_id, value)

    vehicle.setSpeed, vehicle.setSpeedMode, simulation._set_speed = speed, mode, speed
    calls, present = [], 0
    try:
        act = simulation.controller.act
        while not simulation.done:
            observation = simulation.observations()
            simulation.step(act(observation.values, observation.vehicle_ids) if len(observation) else None)
            calls.append(current[:])
            current.clear()
            present += libsumo.vehicle.getIDCount()
    finally:
        vehicle.setSpeed, vehicle.setSpeedMode = real_speed, real_mode
        simulation.close()
    return calls, present


def run_floor(steps: int, commands: tuple[list, int], subscription: bool = False) -> tuple[Clock, int]:
    """The least this control loop costs through libsumo's API: read the state, replay the calls.

    Same network, demand and SUMO work as ``random p=1.0`` (its recorded ``setSpeed`` /
    ``setSpeedMode`` calls are replayed step by step, so the run is the same: checked by the
    vehicle count), with no ecorust per step. Default (the way ``Simulation`` reads): every step
    the vehicle ids and lane ids, then speed, lane position and signals of the vehicles on the
    modeled lanes. ``subscription``: instead the context subscription on ``TL`` that
    ``Simulation`` used before the kernel (same radius and variables), read every step.
    Vehicle-steps: 0 (the caller takes those of the identical ``random`` run).
    """
    from ecorust.sumo.simulation import (
        _CMD_GET_VEHICLE_VARIABLE,
        _VAR_LANE_ID,
        _VAR_LANEPOSITION,
        _VAR_SIGNALS,
        _VAR_SPEED,
    )

    calls, expected = commands
    simulation = Simulation(scenario(1.0, steps), RandomDrift(), record=False)
    simulation.reset(0)
    simulation._shutdown()
    assert simulation.info is not None
    info = simulation.info
    modeled = set(simulation._lane)
    libsumo = _libsumo()
    libsumo.start(sumo_command(simulation))
    raw = libsumo._libsumo
    step, vehicle_count = raw.simulation_step, raw.vehicle_getIDCount
    setters = (raw.vehicle_setSpeed, raw.vehicle_setSpeedMode)
    get_ids, get_lane, get_speed, get_position, get_signals = (
        raw.vehicle_getIDList, raw.vehicle_getLaneID, raw.vehicle_getSpeed, raw.vehicle_getLanePosition,
        raw.vehicle_getSignals)
    if subscription:
        reach = [info.approach_length_m(leg) for leg in info.approach_edges]
        reach += [info.edge_length_m.get(edge, 0.0) for edge in info.exit_edges.values()]
        libsumo.junction.subscribeContext("TL", _CMD_GET_VEHICLE_VARIABLE, max(reach) + 25.0,
                                          [_VAR_SPEED, _VAR_LANE_ID, _VAR_LANEPOSITION, _VAR_SIGNALS])
        read = raw.junction_getContextSubscriptionResults
    present = 0
    with Clock() as clock:
        for index in range(steps):
            if index:
                if subscription:
                    read("TL")
                else:
                    ids = get_ids()
                    kept = [vehicle_id for vehicle_id, lane in zip(ids, map(get_lane, ids))
                            if lane in modeled or lane.startswith(":TL_")]
                    list(map(get_speed, kept)), list(map(get_position, kept)), list(map(get_signals, kept))
            for kind, vehicle_id, value in calls[index]:
                setters[kind](vehicle_id, value)
            step(0.0)
            present += vehicle_count()
    libsumo.close()
    simulation.close()
    if present != expected:
        raise RuntimeError(f"the replay diverged from the recorded run ({present} != {expected} vehicle-steps)")
    return clock, 0


def run_mode(controller, penetration: float, steps: int, record: bool = True) -> tuple[Clock, int]:
    """One ``Simulation`` run; vehicle-steps from its FCD (``record=False``: observed rows only)."""
    simulation = Simulation(scenario(penetration, steps), controller, record=record)
    simulation.reset(0)
    simulation.sumo_cpu_s = 0.0
    observed = 0
    with Clock() as clock:
        if simulation.controller.needs_observations:
            act = simulation.controller.act
            while not simulation.done:
                observation = simulation.observations()
                observed += len(observation)
                simulation.step(act(observation.values, observation.vehicle_ids) if len(observation) else None)
        else:
            simulation.advance()
        if record:
            simulation.finish_raw()
    count = vehicle_steps(simulation) if record else 0
    clock.sumo = simulation.sumo_cpu_s
    clock.observed = observed
    simulation.close()
    return clock, count


def run_traci(steps: int) -> tuple[Clock, int]:
    """The control loop over TraCI's socket, the way IntersectionZoo's code drives SUMO.

    Per departed vehicle a variable subscription (lane, position, speed, acceleration, signals,
    slope); per step one ``getAllSubscriptionResults`` over the socket, a Python state object
    per vehicle, vehicles sorted per lane for leaders and followers (same, left, right lane),
    the signal phase and its remaining time, and one ``slowDown`` per controlled vehicle.
    """
    import traci
    import traci.constants as tc
    from sumo import SUMO_HOME

    simulation = Simulation(scenario(1.0, steps), "human")
    simulation.reset(0)
    simulation.finish_raw()
    assert simulation._run_dir is not None and simulation.info is not None
    binary = str(Path(SUMO_HOME) / "bin" / "sumo")
    command = [
        binary, "--net-file", str(simulation.info.net_file), "--route-files", str(simulation._run_dir / "routes.rou.xml"),
        "--step-length", "0.5", "--seed", "0", "--no-step-log", "true", "--no-warnings", "true", "--time-to-teleport", "-1",
        "--additional-files", str(simulation.directory / "network" / "tls.add.xml"),
    ]
    traci.start(command)
    traci.simulation.subscribe([tc.VAR_DEPARTED_VEHICLES_IDS, tc.VAR_ARRIVED_VEHICLES_IDS])
    variables = [tc.VAR_LANE_ID, tc.VAR_LANEPOSITION, tc.VAR_SPEED, tc.VAR_ACCELERATION, tc.VAR_SIGNALS, tc.VAR_SLOPE]
    rng = np.random.default_rng(0)
    count = 0
    states: dict[str, dict] = {}
    clock = Clock().__enter__()
    for _ in range(steps):
        traci.simulationStep()
        events = traci.simulation.getSubscriptionResults()
        for vehicle_id in events.get(tc.VAR_DEPARTED_VEHICLES_IDS, ()):
            traci.vehicle.subscribe(vehicle_id, variables)
        for vehicle_id in events.get(tc.VAR_ARRIVED_VEHICLES_IDS, ()):
            states.pop(vehicle_id, None)
        results = traci.vehicle.getAllSubscriptionResults()
        lanes: dict[str, list] = {}
        for vehicle_id, values in results.items():
            state = states.setdefault(vehicle_id, {"id": vehicle_id})
            state.update(lane=values[tc.VAR_LANE_ID], position=values[tc.VAR_LANEPOSITION], speed=values[tc.VAR_SPEED],
                         accel=values[tc.VAR_ACCELERATION], signals=values[tc.VAR_SIGNALS], slope=values[tc.VAR_SLOPE])
            lanes.setdefault(state["lane"], []).append(state)
        for members in lanes.values():
            members.sort(key=lambda state: state["position"], reverse=True)
        phase = traci.trafficlight.getPhase("TL")
        remaining = traci.trafficlight.getNextSwitch("TL") - traci.simulation.getTime()
        for lane, members in lanes.items():
            edge, _, index = lane.rpartition("_")
            for position, state in enumerate(members):
                state["leader"] = members[position - 1] if position > 0 else None
                state["follower"] = members[position + 1] if position + 1 < len(members) else None
                for side in (-1, 1):
                    neighbours = lanes.get(f"{edge}_{int(index) + side}", []) if index.isdigit() else []
                    ahead = [other for other in neighbours if other["position"] >= state["position"]]
                    state[f"side{side}"] = (ahead[-1] if ahead else None, neighbours[len(ahead)] if len(ahead) < len(neighbours) else None)
                state["phase"] = (phase, remaining)
                target = max(0.0, min(13.9, state["speed"] + rng.uniform(LOW, HIGH) * 0.5))
                traci.vehicle.slowDown(state["id"], target, 1e-3)
                count += 1
    traci.close()  # waits for the SUMO server: its CPU time is now in the children's times
    clock.__exit__()
    simulation.close()
    return clock, count


def best(runs: list[tuple[Clock, int]]) -> tuple[Clock, int]:
    """Fastest of repeated runs: minimum CPU and minimum wall time (each the least disturbed)."""
    counts = {count for _, count in runs}
    if len(counts) != 1:
        raise RuntimeError(f"repeated runs simulated different vehicle-steps: {sorted(counts)}")
    clock = min((clock for clock, _ in runs), key=lambda clock: clock.cpu)
    clock.wall = min(clock.wall for clock, _ in runs)
    return clock, runs[0][1]


def bench_plan(steps: int, repeat: int, dataset: str | None, intersection: str, specs: list[str] | None = None) -> int:
    """Controllers ``plan[:SETTINGS]`` at 100 % vs ``human`` (same scenario and seed): run-speed ratio and µs per plan."""
    import time as _time

    from ecorust.control import get_controller

    specs = specs or ["plan"]

    if dataset:
        from ecorust.sumo import dataset_scenario

        def make(p):
            return dataset_scenario(dataset, intersection, hour="peak", penetration=p, horizon_steps=steps)
        workload = f"{dataset} intersection {intersection}, peak, {steps} steps"
    else:
        def make(p):
            return scenario(p, steps)
        workload = f"4-way, 2 lanes, 600 veh/h per approach, {steps} steps"
    rows: dict[str, list] = {"human": [], **{spec: [] for spec in specs}}
    per_plan: dict[str, list] = {spec: [] for spec in specs}
    loads = []
    for _ in range(max(1, repeat)):
        for label in rows:
            planned = label != "human"
            controller = get_controller(label) if planned else "human"
            simulation = Simulation(make(1.0 if planned else 0.0), controller, record=True)
            simulation.reset(0)
            acting = 0.0
            with Clock() as clock:
                if planned:
                    act = simulation.controller.act
                    while not simulation.done:
                        observation = simulation.observations()
                        if len(observation):
                            started = _time.perf_counter()
                            actions = act(observation.values, observation.vehicle_ids)
                            acting += _time.perf_counter() - started
                            simulation.step(actions)
                        else:
                            simulation.step(None)
                else:
                    simulation.advance()
                simulation.finish_raw()
            if planned:
                plans = simulation.controller.plans_made
                per_plan[label].append((acting / max(plans, 1) * 1e6, plans))
            simulation.close()
            rows[label].append(clock)
            loads.append(os.getloadavg()[0])
    human = min(rows["human"], key=lambda c: c.wall)
    print(f"workload: {workload}, seed 0; load {min(loads):.1f}–{max(loads):.1f}; fastest of {repeat}")
    print("| run | wall s | CPU s | speed vs human (wall) | speed vs human (CPU) | plans | µs per vehicle-plan |")
    print("|---|---|---|---|---|---|---|")
    print(f"| human p=0 | {human.wall:.2f} | {human.cpu:.2f} | 1.00 | 1.00 | | |")
    for spec in specs:
        plan = min(rows[spec], key=lambda c: c.wall)
        micro, plans = min(per_plan[spec])
        print(f"| {spec} p=1 | {plan.wall:.2f} | {plan.cpu:.2f} | {human.wall / plan.wall:.2f} | "
              f"{human.cpu / plan.cpu:.2f} | {plans} | {micro:.0f} |")
    print("µs per vehicle-plan: controller time per plan made, following the plans between re-plans included")
    return 0


def bench_targets(dataset: str, intersections: list[str], seeds: int, steps: int, workers: int, controllers: str | None = None) -> int:
    """CO2 per vehicle vs human on real intersections, paired over (intersection, seed), 95 % t-intervals."""
    import math
    import time as _time

    import polars as pl

    from ecorust.sumo import dataset_scenario, run_many
    from ecorust.sumo.metrics import run_co2_per_vehicle

    cases = [("human", 0.0), ("glosa", 1.0), ("anticipate", 1.0), ("plan", 1.0), ("glosa", 0.2), ("anticipate", 0.2), ("plan", 0.2)]
    if controllers:  # "SPEC@P;SPEC@P" (';' because plan settings use ',')
        cases = [("human", 0.0)] + [(spec.rpartition("@")[0], float(spec.rpartition("@")[2])) for spec in controllers.split(";")]
    tasks, labels = [], []
    for intersection in intersections:
        for controller, penetration in cases:
            scenario = dataset_scenario(dataset, intersection, hour="peak", penetration=penetration, horizon_steps=steps)
            for seed in range(seeds):
                tasks.append((scenario, controller, seed))
                labels.append((intersection, seed, controller, penetration))
    started = _time.perf_counter()
    results = run_many(tasks, workers=workers, safety=False)
    rows = [
        {"intersection": i, "seed": sd, "controller": c, "penetration": p, "co2": run_co2_per_vehicle(r),
         "throughput_vph": float((r.metrics or {}).get("throughput_vph", math.nan)), "failed": r.failed}
        for (i, sd, c, p), r in zip(labels, results)
    ]
    frame = pl.DataFrame(rows)
    base = frame.filter(pl.col("controller") == "human").select("intersection", "seed", pl.col("co2").alias("h"), pl.col("throughput_vph").alias("ht"))
    joined = frame.filter(pl.col("controller") != "human").join(base, on=["intersection", "seed"])
    joined = joined.with_columns(cut=100.0 * (1.0 - pl.col("co2") / pl.col("h")), dtp=pl.col("throughput_vph") / pl.col("ht") - 1.0)
    from scipy import stats

    print(f"workload: {dataset}, intersections {', '.join(intersections)}, {seeds} seed(s), peak, {steps} steps; "
          f"suite neuralmoves 20 °C/50 %; {len(tasks)} runs in {_time.perf_counter() - started:.0f} s, load {os.getloadavg()[0]:.1f}")
    print("| adoption | controller | CO2 cut vs human (mean, 95 % t-interval over pairs) | throughput vs human | pairs |")
    print("|---|---|---|---|---|")
    for (controller, penetration), group in sorted(joined.group_by(["controller", "penetration"]), key=lambda kv: (-kv[0][1], kv[0][0])):
        cuts = group["cut"].drop_nans().to_numpy()
        n = len(cuts)
        half = stats.t.ppf(0.975, n - 1) * cuts.std(ddof=1) / math.sqrt(n) if n > 1 else math.nan
        print(f"| {penetration:.0%} | {controller} | {cuts.mean():+.1f} % [{cuts.mean() - half:+.1f}, {cuts.mean() + half:+.1f}] "
              f"| {100 * group['dtp'].mean():+.1f} % | {n} |")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", default=None, help="only: CO2 vs human on these comma-separated intersections of --dataset")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--controllers", default=None, help="with --targets: 'SPEC@ADOPTION;...' instead of the default set")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--plan", action="store_true", help="only: controller plan at 100 %% vs human (speed ratio, µs per plan)")
    parser.add_argument("--dataset", default=None, help="with --plan: a dataset (e.g. the Salt Lake City folder)")
    parser.add_argument("--intersection", default="0", help="with --plan --dataset: intersection id")
    parser.add_argument("--plan-specs", default=None,
                        help="with --plan: `;`-separated controller specs to time (default `plan`), "
                             "e.g. 'plan;plan:min_stage=15'")
    parser.add_argument("--steps", type=int, default=1800)
    parser.add_argument("--traci-steps", type=int, default=600, help="TraCI is slow: fewer steps (rate is per vehicle-step)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per mode (interleaved); the fastest is reported")
    args = parser.parse_args()
    tempfile.tempdir = tempfile.gettempdir()
    if args.plan:
        specs = [spec.strip() for spec in args.plan_specs.split(";") if spec.strip()] if args.plan_specs else None
        for spec in specs or []:
            if spec.partition(":")[0] != "plan":
                parser.error(f"--plan-specs: `{spec}` is not `plan` or `plan:SETTINGS`")
        return bench_plan(args.steps, args.repeat, args.dataset, args.intersection, specs)
    if args.targets:
        return bench_targets(args.dataset, args.targets.split(","), args.seeds, args.steps, args.workers, args.controllers)
    steps = args.steps
    commands = record_commands(steps)
    modes = {
        "sumo (no Python, no outputs)": lambda: run_sumo_only(steps),
        "sumo + outputs (FCD, trip info)": lambda: run_sumo_only(steps, outputs=True),
        "human (no Python per step)": lambda: run_mode("human", 0.0, steps),
        "glosa p=0.5 (no Python per step)": lambda: run_mode("glosa", 0.5, steps),
        "random p=1.0, no outputs": lambda: run_mode(RandomDrift(), 1.0, steps, record=False),
        "random p=1.0 + outputs (FCD, trip info)": lambda: run_mode(RandomDrift(), 1.0, steps),
        "floor: state read + recorded calls replayed": lambda: run_floor(steps, commands),
        "floor (subscription read) + calls replayed": lambda: run_floor(steps, commands, subscription=True),
        f"TraCI loop p=1.0 ({args.traci_steps} steps)": lambda: run_traci(args.traci_steps),
    }
    runs: dict[str, list] = {label: [] for label in modes}
    loads = []
    for _ in range(max(1, args.repeat)):
        for label, mode in modes.items():  # interleaved: a load change hits every mode alike
            runs[label].append(mode())
            loads.append(os.getloadavg()[0])
    no_outputs, with_outputs = runs["random p=1.0, no outputs"], runs["random p=1.0 + outputs (FCD, trip info)"]
    if {clock.observed for clock, _ in no_outputs} != {clock.observed for clock, _ in with_outputs}:
        raise RuntimeError("the runs with and without outputs differ: cannot share the vehicle-step count")
    runs["random p=1.0, no outputs"] = [(clock, with_outputs[0][1]) for clock, _ in no_outputs]
    for label in ("floor: state read + recorded calls replayed", "floor (subscription read) + calls replayed"):
        runs[label] = [(clock, with_outputs[0][1]) for clock, _ in runs[label]]
    sumo_count = runs["sumo + outputs (FCD, trip info)"][0][1]
    runs["sumo (no Python, no outputs)"] = [(clock, sumo_count) for clock, _ in runs["sumo (no Python, no outputs)"]]
    results = [(label, *reversed(best(label_runs))) for label, label_runs in runs.items()]
    rates = {label: count / clock.cpu for label, count, clock in results}
    walls = {label: count / clock.wall for label, count, clock in results}
    reference = {"cpu": rates["sumo (no Python, no outputs)"], "wall": walls["sumo (no Python, no outputs)"]}
    traci_label = results[-1][0]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {sys.version.split()[0]}; load average "
          f"{min(loads):.1f}–{max(loads):.1f} during the runs (shared CPU: fastest of {args.repeat} interleaved runs)")
    print(f"workload: 4-way, 2 lanes, 600 veh/h per approach, {steps} steps of 0.5 s, seed 0")
    header = (f"| {'mode':46s} | {'veh-steps':>9s} | {'wall s':>7s} | {'CPU s':>7s} | {'in SUMO':>7s} | {'veh-steps/CPU s':>15s} "
              f"| {'vs SUMO':>7s} | {'vs TraCI':>8s} | {'wall vs SUMO':>12s} | {'wall vs TraCI':>13s} |")
    print(header)
    print("|" + "|".join("-" * (len(cell) + 0) for cell in header.split("|")[1:-1]) + "|")
    for label, count, clock in results:
        share = f"{clock.sumo / clock.cpu:7.0%}" if getattr(clock, "sumo", None) else f"{'':7s}"
        print(f"| {label:46s} | {count:9d} | {clock.wall:7.2f} | {clock.cpu:7.2f} | {share} | {rates[label]:15.0f} "
              f"| {rates[label] / reference['cpu']:7.2f} | {rates[label] / rates[traci_label]:8.1f} "
              f"| {walls[label] / reference['wall']:12.2f} | {walls[label] / walls[traci_label]:13.1f} |")
    print("Ratios are per vehicle-step. `vs SUMO`/`vs TraCI`: CPU-time rates; `wall vs ...`: wall-time rates. "
          "`in SUMO`: share of the run's CPU time inside SUMO's simulationStep (output writing included).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
