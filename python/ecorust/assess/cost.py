"""How much traffic a run will simulate, before it is simulated: the cost model's load term.

A SUMO run's CPU time grows with the vehicles it moves — every vehicle in the network costs the
simulator, the FCD output and the scoring each step — so the printed estimate of ``ecorust
assess`` prices a run by its **expected vehicle-steps** (Σ over the measured steps of the vehicles
in the network, the row count of its trajectories), not by its steps alone. A run of twice the
horizon on an oversaturated approach moves far more than twice the vehicle-steps (the queue keeps
growing), which a per-step price cannot see.

:func:`expected_vehicle_steps` predicts them with a deterministic fluid (point-queue) model of each
incoming leg, on 1-s steps:

- vehicles enter at the leg's demand ``q`` (veh/s: ``inflow_vph_per_lane × lanes / 3600``, as
  :mod:`ecorust.sumo.demand` draws them) and reach the stop line ``FEEDER_S`` + lane length / speed
  limit later (the ghost feeder edge, then the approach);
- the stop line discharges ``lanes / SATURATION_HEADWAY_S`` veh/s while the leg's signal group is
  green (its through green and yellow, placed in the cycle as the plan places it; on a published
  network without an ecorust plan, ``signal_time_ratio × CYCLE_S`` of green);
- the queue holds at most ``lanes × lane length / JAM_SPACING_M`` vehicles; arrivals beyond it
  stay in SUMO's insertion queue, where they are not simulated;
- a vehicle leaves the network the exit's mean travel time after crossing the line.

The constants were chosen, and the CPU coefficients of
:data:`ecorust.assess.profiles.RUN_CPU_PER_VEHICLE_STEP_S` and its neighbours fitted, on the 6,524
runs of three measured jobs on 2 cores (2026-12-17): the quick profile on the sample city (881
runs) and on the 40 Salt Lake City intersections (1,478 runs), and ``--profile full --controller
glosa`` on the same 40 (3,565 runs, 1,550 steps each, held-green ceiling runs included).
Predicted vehicle-steps correlate with the measured ones at r = 0.85–0.96 per run for the quick
jobs and 0.65–0.95 for the full one; each job's total worker CPU is reproduced within 7 %
(bench/README.md, "Cost model in vehicle-steps").
"""

from __future__ import annotations

import functools
import logging
from typing import Any

__all__ = [
    "SATURATION_HEADWAY_S",
    "FEEDER_S",
    "JAM_SPACING_M",
    "CYCLE_S",
    "expected_vehicle_steps",
    "task_vehicle_steps",
]

SATURATION_HEADWAY_S = 2.5
"""Discharge headway per lane at the stop line in green (s; 1,440 veh/h/lane)."""
FEEDER_S = 15.0
"""Travel time from insertion (the ghost feeder edge) to the start of the approach (s)."""
JAM_SPACING_M = 7.5
"""Space one queued vehicle takes (m: a 5-m car and SUMO's 2.5-m minimum gap)."""
CYCLE_S = 90.0
"""Cycle assumed where the scenario runs a published network's own program (no ecorust plan)."""


def _green_windows(scenario) -> dict[str, tuple[float, float, float]]:
    """``leg → (cycle, start of its green within the cycle, green + yellow)`` (s)."""
    plan = scenario.signal
    out: dict[str, tuple[float, float, float]] = {}
    for leg in scenario.legs:
        if plan is None:
            share = leg.signal_time_ratio if leg.signal_time_ratio > 0 else 0.5
            out[leg.name] = (CYCLE_S, 0.0, share * CYCLE_S)
            continue
        index = next((i for i, group in enumerate(plan.groups) if leg.name in group), None)
        if index is None:  # a leg no group serves never gets green
            out[leg.name] = (plan.cycle_s, 0.0, 0.0)
            continue
        lefts = plan.left_greens_s or (0.0,) * len(plan.groups)
        start = 0.0
        for i in range(index):
            start += plan.greens_s[i] + plan.yellow_s + (lefts[i] + plan.yellow_s if lefts[i] > 0 else 0.0)
        if lefts[index] > 0:
            start += lefts[index] + plan.yellow_s
        out[leg.name] = (plan.cycle_s, (start - plan.offset_s) % plan.cycle_s, plan.greens_s[index] + plan.yellow_s)
    return out


def expected_vehicle_steps(scenario) -> float:
    """Expected Σ over the measured steps of the vehicles in the network (fluid model above).

    Examples
    --------
    One 1-lane leg, 360 veh/h, always green: after the fill-up the network holds
    ``q × (feeder + approach + exit) = 0.1 × (15 + 20 + 20) = 5.5`` vehicles.
    """
    step = 1.0
    duration = scenario.duration_s
    warmup = scenario.warmup_s
    windows = _green_windows(scenario)
    outgoing = [leg for leg in scenario.legs if leg.num_lane_out > 0]
    exit_s = sum(leg.lane_length_m / leg.speed_limit_mps for leg in outgoing) / len(outgoing) if outgoing else 0.0
    exit_steps = int(round(exit_s / step))
    count = int(duration / step)
    in_network = [0.0] * count
    for leg in scenario.legs:
        rate = leg.inflow_vph_per_lane * leg.num_lane_in / 3600.0
        if rate <= 0:
            continue
        cycle, start, green = windows[leg.name]
        capacity = leg.num_lane_in / SATURATION_HEADWAY_S * step
        storage = leg.num_lane_in * leg.lane_length_m / JAM_SPACING_M
        to_line = FEEDER_S + leg.lane_length_m / leg.speed_limit_mps
        queue = admitted = crossed = 0.0
        served: list[float] = []
        for k in range(count):
            t = k * step
            open_now = green > 0 and ((t - start) % cycle) < green
            arriving = rate * step if t >= to_line else 0.0
            discharge = capacity if open_now else 0.0
            # A full queue blocks further arrivals: they wait outside the network (insertion queue).
            arriving = min(arriving, max(storage - queue, 0.0) + discharge)
            out = min(queue + arriving, discharge)
            queue += arriving - out
            admitted += arriving
            served.append(out)
            # In the network: those in transit to the line (q × to_line once it has filled) plus
            # those admitted to the queue, less those that have crossed and left by the exit.
            entered = min(rate * (t + step), rate * to_line + admitted)
            if k >= exit_steps:
                crossed += served[k - exit_steps]
            in_network[k] += entered - crossed
    first = int(warmup / step)
    measured = in_network[first:]
    mean = sum(measured) / len(measured) if measured else 0.0
    return mean * scenario.horizon_steps


@functools.lru_cache(maxsize=65536)
def _cached(approaches: tuple, intersection_dir: str | None, hour: str, warmup: int, horizon: int,
            inflow_increase_pct: float, held_group: tuple[str, ...] | None) -> float:
    from ecorust.assess.tasks import scenario_of

    scenario = scenario_of(approaches=approaches, intersection_dir=intersection_dir, hour=hour, penetration=0.0,
                           key="cost", warmup_steps=warmup, horizon_steps=horizon,
                           inflow_increase_pct=inflow_increase_pct, held_group=held_group)
    return expected_vehicle_steps(scenario)


def task_vehicle_steps(task: Any) -> float | None:
    """:func:`expected_vehicle_steps` of a :class:`~ecorust.assess.tasks.SimulationTask` (cached
    per intersection, hour, horizon, inflow and held group); ``None`` where its scenario cannot be
    built (the run itself will report why)."""
    from ecorust.exceptions import EcorustError

    logger = logging.getLogger("ecorust.sumo.scenario")
    previous = logger.level
    logger.setLevel(logging.ERROR)  # the run warns about lane mismatches itself; the estimate must not repeat it
    try:
        return _cached(task.approaches, task.intersection_dir, task.hour, task.warmup_steps, task.horizon_steps,
                       float(task.inflow_increase_pct), tuple(task.held_group) if task.held_group else None)
    except EcorustError:
        return None
    finally:
        logger.setLevel(previous)

