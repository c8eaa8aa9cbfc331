"""The per-vehicle optimum: the best any single-vehicle eco-driving controller could do on a run.

Offline, on the recorded ``human`` run of a scenario, every vehicle that completed the traversal
is given the planner's dynamic programme (:func:`ecorust.control.plan.plan_single`, the kernel of
controller ``plan``) with **perfect knowledge** of when it could cross: its own crossing time in
the human run. So for each vehicle, from where it enters the V2I range (750 m before the stop
line, or where it enters the approach if that is nearer):

- **window**: cross the stop line no earlier than the human did (the signal and the queue ahead
  held it until then). Two windows are planned and the cheaper kept: the *same* crossing time
  (within one time bin, 1 s) at no more than the human's speed at the line (the queue
  discharging ahead of it) — no other vehicle's crossing changes; and any *later* time up to the
  end of the green it crossed in, at any speed up to the limit — the end of that green is read
  from the run itself (the last crossing of its movement, origin → destination, reached through
  crossings at most :data:`BURST_GAP_S` apart), so the window is always inside a green. The later
  window is optimistic about the vehicle ahead (it may cross at speed behind a slow leader): an
  upper bound for one vehicle, not a safe controller;
- **stop option**: where and until when the human stood first, if it stopped;
- **speed limit** of its approach, the planner's acceleration bounds, and its departure to the
  speed limit over the planner's departure stretch.

Both sides are priced with the *same* rate table: the suite's rates for the vehicle's own
class/fuel/model year on the planner's grid (0.5 m/s × 0.25 m/s², grade 0, at one temperature and
humidity), so the comparison is not moved by the interpolation or the grade. The human's CO2 is
that of its recorded speed and acceleration over the same stretch (entry → stop line + the
departure length); the plan's is re-integrated from its (distance, speed) nodes at constant
acceleration between nodes, plus idling at the stop until the crossing time, so a value of time
the planner uses internally is not counted as CO2.

:func:`optimum_summary` gives the saving as a share of the stretch's CO2 and as a share of the
vehicles' whole-traversal CO2 (comparable with E and with the signal-free ceiling of
:mod:`ecorust.sumo.ceiling`). Vehicles are independent: it bounds controllers that act on one
vehicle at a time behind the recorded queue — not ones that shorten the queue itself (a platoon
of eco-drivers, or a different signal), which is what the signal-free ceiling allows.

**What the DP finds is a feasible profile, not the exact optimum**: the planner's grid (20
distance stages, 1 m/s speeds, the acceleration bounds per stage) cannot represent every profile,
and on queued approaches it often cannot represent the human's own creeping (measured on Salt Lake
City intersections 0, 3, 8, 12 and 16, 600 steps, neuralmoves: the DP's profile is cheaper than
the human's recorded one for 38–58 % of the vehicles; its free and stop profiles cost 2–4 g more
than the human's on average). The human's own profile is feasible with the same crossing time, so the
column ``best_g = min(optimum_g, human_g)`` is the best profile known per vehicle and
``saving_best_pct`` its saving: a lower bound on what the exact per-vehicle optimum would save.
``saving_pct`` (the DP alone) measures the planner's DP itself — what controller ``plan`` could
reach with perfect knowledge.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import polars as pl

from ecorust.exceptions import EcorustError
from ecorust.control.plan import ACCEL_MIN, ACCEL_STEP, SPEED_STEP, PlanSettings, plan_single, rate_tables

__all__ = ["V2I_RANGE_M", "per_vehicle_optimum", "optimum_summary", "profile_co2"]

V2I_RANGE_M = 750.0
"""SPaT range of the study's V2I assumption (m before the stop line)."""

_STANDING_MPS = 0.5
BURST_GAP_S = 8.0
"""Crossings of one movement at most this far apart belong to one green (a red is longer)."""
_SUBSTEP_S = 0.5


def _rate(table: np.ndarray, speed: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a ``(speeds, accels)`` rate table (g/s), clipped to the grid."""
    speeds, accels = table.shape
    x = np.clip(np.asarray(speed, dtype=np.float64) / SPEED_STEP, 0.0, speeds - 1.0)
    y = np.clip((np.asarray(accel, dtype=np.float64) - ACCEL_MIN) / ACCEL_STEP, 0.0, accels - 1.0)
    i, j = np.minimum(np.floor(x).astype(np.int64), speeds - 2), np.minimum(np.floor(y).astype(np.int64), accels - 2)
    fx, fy = x - i, y - j
    return ((1 - fx) * (1 - fy) * table[i, j] + fx * (1 - fy) * table[i + 1, j]
            + (1 - fx) * fy * table[i, j + 1] + fx * fy * table[i + 1, j + 1])


def profile_co2(table: np.ndarray, distance_m: np.ndarray, speed_mps: np.ndarray, *, until_m: float | None = None,
                arrival_s: float | None = None) -> tuple[float, float]:
    """CO2 (g) and time (s) of a planned profile: nodes at ``distance_m`` before the stop line
    (decreasing, negative past it) with speeds ``speed_mps``, constant acceleration between
    nodes; the profile is cut at ``until_m`` past the line. With ``arrival_s`` the vehicle idles
    before the line for whatever time the moving part leaves until it crosses then (a stop plan).

    Examples
    --------
    A constant 10 m/s over 100 m on a flat table of 2 g/s: 10 s, 20 g.

    >>> table = np.full((40, 25), 2.0)
    >>> [round(x, 6) for x in profile_co2(table, np.array([100.0, 50.0, 0.0]), np.array([10.0, 10.0, 10.0]))]
    [20.0, 10.0]
    """
    d = np.asarray(distance_m, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    grams = seconds = moving_before_line = 0.0
    for k in range(len(d) - 1):
        start, end = d[k], d[k + 1]
        if until_m is not None and start <= -until_m:
            break
        length = start - end
        if length <= 0:
            continue
        v0, v1 = v[k], v[k + 1]
        if until_m is not None and end < -until_m:
            # Cut inside the segment: speed at the cut from v² = v0² + 2 a s.
            share = (start + until_m) / length
            v1 = math.sqrt(max(v0 * v0 + share * (v1 * v1 - v0 * v0), 0.0))
            length, end = start + until_m, -until_m
        if v0 + v1 <= 0:
            continue
        duration = 2 * length / (v0 + v1)
        accel = (v1 - v0) / duration
        steps = max(1, int(math.ceil(duration / _SUBSTEP_S)))
        mid = (np.arange(steps) + 0.5) * duration / steps
        grams += float(_rate(table, v0 + accel * mid, np.full(steps, accel)).sum() * duration / steps)
        seconds += duration
        if end >= 0:
            moving_before_line += duration
    if arrival_s is not None and arrival_s > moving_before_line:
        idle = arrival_s - moving_before_line
        grams += float(_rate(table, np.zeros(1), np.zeros(1))[0]) * idle
        seconds += idle
    return float(grams), float(seconds)


def _distances(speed: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative distance (m) of a speed trace (trapezoid)."""
    out = np.zeros(len(speed))
    out[1:] = np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)
    return out


def per_vehicle_optimum(
    result: Any,
    suite: Any = "neuralmoves",
    *,
    temperature: float = 20.0,
    humidity: float = 50.0,
    settings: PlanSettings | None = None,
    step_s: float = 0.5,
) -> pl.DataFrame:
    """The per-vehicle optimum of every complete vehicle of a recorded run (module docstring).

    Parameters
    ----------
    result
        A :class:`ecorust.sumo.SimulationResult` (normally of controller ``human``): its
        ``trajectories`` (``vehicle_id, t, speed, accel, segment``, ...) and ``vehicles``.
    suite
        Emission suite (name or loaded) whose rates are minimised and compared.
    temperature, humidity
        Condition of the rate table.
    settings
        Planner settings (default :class:`~ecorust.control.plan.PlanSettings` with
        ``stop_penalty=0``: the optimum minimises CO2 alone).
    step_s
        The run's step length (s).

    Returns
    -------
    polars.DataFrame
        One row per vehicle: ``vehicle_id, leg, kind`` (of the cheaper plan), ``window``
        (``same`` or ``later``), ``entry_distance_m, crossing_s`` (the human's, after entry),
        ``green_left_s`` (of its green after that), ``arrival_s`` (the plan's), ``stretch_m``,
        and grams over the stretch: ``human_g``, ``same_time_g`` (the same-time plan; NaN when it
        had none), ``optimum_g`` (the cheaper plan), ``best_g`` (the better of plan and human);
        ``human_total_g`` is the human's whole traversal (the share of :func:`optimum_summary`).
    """
    from ecorust.emissions import load_suite

    loaded = load_suite(suite) if isinstance(suite, str) else suite
    # The optimum prices CO2 alone: no stop penalty (the online planner's price on a standing start).
    settings = settings or PlanSettings(suite=getattr(loaded, "name", str(suite)), temperature=temperature, humidity=humidity,
                                        stop_penalty=0.0)
    vehicles = result.vehicles
    if not vehicles.height or "complete" not in vehicles.columns:
        return pl.DataFrame()
    complete = vehicles.filter(pl.col("complete"))
    models = loaded.model_index(complete["vehicle_class"], complete["fuel"], complete["model_year"])
    info = {row["vehicle_id"]: (row, int(model)) for row, model in zip(complete.iter_rows(named=True), models, strict=True)}
    trajectories = result.trajectories.filter(pl.col("vehicle_id").cast(pl.String).is_in(list(info))).sort("vehicle_id", "t")
    inputs = []
    for (vehicle_id,), part in trajectories.group_by("vehicle_id", maintain_order=True):
        row, model = info[str(vehicle_id)]
        if model < 0:
            continue  # zero-emission vehicle: nothing to save
        segment = part["segment"].to_list()
        if "approach" not in segment:
            continue
        first = segment.index("approach")
        after = [k for k in range(first, len(segment)) if segment[k] != "approach"]
        if not after:
            continue
        cross = after[0]
        speed = part["speed"].to_numpy().astype(np.float64)
        t = part["t"].to_numpy().astype(np.float64)
        dist = _distances(speed, step_s)
        line = 0.5 * (dist[cross - 1] + dist[cross]) if cross > first else dist[cross]
        crossing_t = 0.5 * (t[cross - 1] + t[cross]) if cross > first else t[cross]
        # Entry: the first approach row within the V2I range of the stop line.
        entry = first + int(np.argmax(line - dist[first:cross + 1] <= V2I_RANGE_M))
        if line - dist[entry] < 5.0:
            continue
        inputs.append({"vehicle_id": str(vehicle_id), "row": row, "model": model, "speed": speed, "t": t, "dist": dist,
                       "accel": part["accel"].to_numpy().astype(np.float64), "entry": entry, "cross": cross, "line": line,
                       "crossing_t": crossing_t, "movement": (row.get("origin"), row.get("destination"))})
    _burst_ends(inputs)
    rows = []
    for item in inputs:
        planned = _plan_vehicle(item, loaded, settings, temperature, humidity, step_s)
        if planned is not None:
            rows.append(planned)
    return pl.DataFrame(rows, infer_schema_length=None) if rows else pl.DataFrame()


def _burst_ends(inputs: list[dict[str, Any]]) -> None:
    """``green_end``: per vehicle, the last crossing of its movement (origin → destination) reached
    from its own through crossings at most :data:`BURST_GAP_S` apart — the green it crossed in
    lasted at least that long."""
    by_movement: dict[Any, list[dict[str, Any]]] = {}
    for item in inputs:
        by_movement.setdefault(item["movement"], []).append(item)
    for items in by_movement.values():
        items.sort(key=lambda item: item["crossing_t"])
        end = items[-1]["crossing_t"]
        for position in range(len(items) - 1, -1, -1):
            if position < len(items) - 1 and items[position + 1]["crossing_t"] - items[position]["crossing_t"] > BURST_GAP_S:
                end = items[position]["crossing_t"]
            items[position]["green_end"] = end


def _plan_vehicle(item: dict[str, Any], loaded: Any, settings: PlanSettings, temperature: float, humidity: float,
                  step_s: float) -> dict[str, Any] | None:
    """The same-time and the later-in-the-green plans of one vehicle, priced against its own trace."""
    speed, t, dist, accel = item["speed"], item["t"], item["dist"], item["accel"]
    entry, cross, line, row, model = item["entry"], item["cross"], item["line"], item["row"], item["model"]
    distance = float(line - dist[entry])
    limit = float(row["speed_limit_mps"])
    cross_speed = 0.5 * (speed[cross - 1] + speed[cross]) if cross > entry else speed[cross]
    cap = max(math.ceil(cross_speed / SPEED_STEP) * SPEED_STEP, 1.0)
    earliest = float(item["crossing_t"] - t[entry])
    standing = np.flatnonzero(speed[entry:cross] < _STANDING_MPS)
    if standing.size:
        stop_distance = float(line - dist[entry + standing[0]])
        release = float(t[entry + standing[-1]] - t[entry] + step_s)
    else:
        stop_distance, release = 0.0, max(earliest - 1.0, 0.0)
    table = rate_tables(loaded, np.array([model]), [(temperature, humidity)], max(limit, float(speed.max())) * 1.2)[0]
    # (window, arrival speed cap): the human's crossing time at no more than its speed there; and
    # any later time up to the end of its green (seen from its movement's crossings) at any speed.
    windows = {"same": (earliest, earliest + settings.time_step, min(cap, limit))}
    later = float(item["green_end"] - t[entry])
    if later > earliest + settings.time_step:
        windows["later"] = (earliest + settings.time_step, later, limit)
    priced = {}
    for label, (low, high, speed_cap) in windows.items():
        try:
            plan = plan_single(loaded, model, distance, float(speed[entry]), limit, low, latest_s=high,
                               arrival_speed_cap_mps=speed_cap, stop_distance_m=stop_distance, release_s=release,
                               settings=settings)
        except EcorustError:  # an infeasible window for this vehicle's inputs: no bound from it
            continue
        if math.isfinite(plan["co2_g"]):
            priced[label] = plan
    if not priced:
        return None
    # Both plans share the departure stretch (to the speed limit at the departure acceleration).
    stretch = min(float(-next(iter(priced.values()))["distance_m"].min()), float(dist[-1] - line))
    end = int(np.searchsorted(dist, line + stretch, side="right"))
    human = float(_rate(table, speed[entry:end], accel[entry:end]).sum() * step_s)
    total = float(_rate(table, speed, accel).sum() * step_s)
    grams = {label: profile_co2(table, plan["distance_m"], plan["speed_mps"], until_m=stretch,
                                arrival_s=plan["arrival_s"] if plan["kind"] == "stop" else None)[0]
             for label, plan in priced.items()}
    best = min(grams, key=grams.__getitem__)
    return {"vehicle_id": item["vehicle_id"], "leg": row.get("origin"), "kind": priced[best]["kind"], "window": best,
            "entry_distance_m": distance, "crossing_s": earliest, "green_left_s": max(later - earliest, 0.0),
            "arrival_s": float(priced[best]["arrival_s"]), "stretch_m": distance + stretch, "human_g": human,
            "same_time_g": grams.get("same", math.nan), "optimum_g": grams[best], "best_g": min(human, grams[best]),
            "human_total_g": total}


def optimum_summary(frame: pl.DataFrame) -> dict[str, float]:
    """``saving_stretch_pct`` (1 − Σ optimum / Σ human over the stretch), ``saving_pct`` (the same
    grams as a share of the vehicles' whole-traversal CO2: comparable with E and the ceiling),
    ``saving_best_pct`` (the same with ``best_g``), ``dp_better_share`` (vehicles whose DP profile
    is cheaper than their own), ``vehicles`` and the share of each plan kind."""
    if frame.is_empty():
        return {"vehicles": 0, "saving_stretch_pct": math.nan, "saving_pct": math.nan, "saving_best_pct": math.nan}
    human, optimum, best, total = (float(frame[c].sum()) for c in ("human_g", "optimum_g", "best_g", "human_total_g"))
    out = {"vehicles": frame.height, "saving_stretch_pct": 100 * (1 - optimum / human) if human > 0 else math.nan,
           "saving_pct": 100 * (human - optimum) / total if total > 0 else math.nan,
           "saving_best_pct": 100 * (human - best) / total if total > 0 else math.nan,
           "dp_better_share": float((frame["optimum_g"] < frame["human_g"]).mean())}
    for kind in ("free", "glide", "stop"):
        out[f"share_{kind}"] = float((frame["kind"] == kind).mean())
    return out
