"""Trajectories and traffic metrics of a finished run (pure Polars on SUMO's outputs).

Definitions (all over the measured window, after the warm-up, unless said otherwise; a vehicle
"waits" or "halts" below 0.1 m/s, SUMO's own threshold):

``throughput_veh`` / ``throughput_vph``
    Vehicles entering an outgoing approach of ``TL`` during the window (count, and per hour).
``queue_ratio_mean`` / ``queue_ratio_max`` (also per leg in ``approaches``)
    Queue at the downstream ghost: per step and outgoing lane, the distance from the lane end
    to the rear of the farthest halting vehicle, over the lane length; per leg the maximum over
    its lanes; mean and maximum over steps; overall the maximum over legs. The study's
    following-intersection constraint compares this with τ = 0.3.
``upstream_wait_s``
    Mean waiting time per vehicle at the upstream ghosts, including vehicles waiting to be
    inserted: for every vehicle whose planned departure lies in the window, its insertion delay
    (actual or, if still waiting at the end, the end time minus the planned departure) plus
    its halting time on the ghost's feeder edges.
``travel_time_s``, ``delay_s``, ``stops``
    Per vehicle that traversed the modeled approaches (incoming approach, junction, outgoing
    approach) entirely inside the window: time on them, the sum over its steps of
    ``dt · (1 − v / v_limit)``, and the number of times it came to a halt; means over vehicles.
``tuning_delay_s``
    The signal-tuning objective: total delay on the incoming approaches and in the junction of
    all vehicles plus all insertion delays, over the vehicles concerned.
``co2_g_per_vehicle`` (per emission condition in ``emissions``; :func:`co2_per_vehicle`)
    THE measure compared everywhere (``ecorust simulate``, :mod:`ecorust.rl.evaluate`,
    ``ecorust assess``; DESIGN §3 "CO2 per vehicle"): the grams of CO2 each vehicle emits on the
    incoming approach, in the junction and on the outgoing approach, summed per vehicle, and
    averaged over the vehicles that completed that traversal inside the measured window
    (``completed_vehicles``). A per-vehicle-*seen* average would reward a controller that holds
    vehicles back: the vehicles it keeps queued or out of the network count with a partial (or
    no) trajectory. ``co2_g`` is the total over all vehicle-steps, ``co2_g_per_vehicle_seen``
    ``co2_g`` over every vehicle seen (diagnostics only).
``vehicles_demanded``, ``vehicles_never_inserted``, ``backlog_flagged``
    The insertion backlog (:mod:`ecorust.sumo.backlog`), counted and reported with every run,
    never silently dropped.
Safety (SUMO ``device.ssm``; conflicts that begin after the warm-up)
    ``conflicts`` (distinct conflicts: the device logs each in the output of both vehicles, and
    :func:`encounters` merges the two records; ``SimulationResult.conflicts`` keeps the raw records),
    ``ttc_min_s`` (mean of each conflict's minimum TTC, over the conflicts whose TTC is
    within the device's 3-s threshold: :func:`mean_conflict_ttc`), ``ttc_severe`` (the
    number of conflicts whose minimum TTC is below :data:`SEVERE_TTC_S`, 1.5 s: a count, so that
    fewer mild conflicts cannot make it look worse the way they move the mean), ``pet_s`` (mean PET),
    ``drac_max_mps2`` (mean of maximum DRAC), ``max_speed_mps`` (MaxS: mean over conflicts of
    the higher of the two vehicles' speeds at the minimum-TTC time), ``speed_difference_mps``
    (DeltaS: mean absolute speed difference then), and ``deceleration_rate_mps2`` (DR: mean
    over vehicles of their strongest deceleration on the modeled approaches).
Conservation: ``vehicles_loaded`` (vehicles due to depart before the last step) ``=
vehicles_arrived + vehicles_running + vehicles_pending``.
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ecorust.sumo.network import NetworkInfo

__all__ = [
    "SimulationResult",
    "TRAJECTORY_COLUMNS",
    "build_result",
    "co2_per_vehicle",
    "complete_vehicle_ids",
    "read_ssm",
    "SEVERE_TTC_S",
    "SSM_TTC_THRESHOLD_S",
    "mean_conflict_ttc",
    "severe_conflicts",
    "encounters",
    "run_co2_per_vehicle",
    "score_co2",
]

logger = logging.getLogger(__name__)

#: Trajectory columns (DESIGN §3) plus ``leg`` (leg of the edge the vehicle is on).
TRAJECTORY_COLUMNS = (
    "scenario_key", "vehicle_id", "t", "speed", "accel", "grade", "vehicle_class", "fuel",
    "model_year", "controlled", "segment", "leg",
)
HALT_MPS = 0.1


@dataclass
class SimulationResult:
    """Output of one simulation.

    Attributes
    ----------
    scenario_key, controller, seed
        What ran.
    trajectories
        One row per vehicle-step on the modeled approaches (DESIGN §3 schema + ``leg``).
    metrics
        Scalar metrics (see :mod:`ecorust.sumo.metrics`).
    approaches
        Per-leg metrics: ``leg``, ``inflow_vph`` (realised departures per hour),
        ``queue_ratio_mean``, ``queue_ratio_max``, ``upstream_wait_s``.
    emissions
        Per condition: ``condition``, ``co2_g``, ``co2_g_per_vehicle``; ``None`` unscored.
    conflicts
        SSM conflicts (``ego``, ``foe``, ``begin``, ``ttc_s``, ``drac_mps2``, ``pet_s``,
        ``max_speed_mps``, ``speed_difference_mps``); empty without safety.
    vehicles
        The demand table joined with SUMO's trip info (``actual_depart_s``, ``arrival_s``), and
        ``complete``: the vehicle traversed the modeled approaches entirely inside the window
        (the vehicles behind ``travel_time_s``, ``delay_s``, ``stops`` and ``co2_g_per_vehicle``).
    """

    scenario_key: str
    controller: str
    seed: int
    trajectories: pl.DataFrame
    metrics: dict[str, float]
    approaches: pl.DataFrame
    emissions: pl.DataFrame | None = None
    conflicts: pl.DataFrame = field(default_factory=pl.DataFrame)
    vehicles: pl.DataFrame = field(default_factory=pl.DataFrame)
    failed: bool = False
    error: str | None = None

    def metrics_frame(self) -> pl.DataFrame:
        """One row: key, controller, seed and every scalar metric (emissions as ``co2_g_per_vehicle__<condition>``)."""
        row: dict[str, Any] = {"scenario_key": self.scenario_key, "controller": self.controller, "seed": self.seed}
        row.update(self.metrics)
        if self.emissions is not None:
            for condition, value in zip(self.emissions["condition"], self.emissions["co2_g_per_vehicle"]):
                row[f"co2_g_per_vehicle__{condition}"] = value
        return pl.DataFrame([row])


def _lane_lookup(info: NetworkInfo) -> pl.DataFrame:
    rows = []
    for leg, chain in info.approach_edges.items():
        for edge in chain:
            for index in range(info.edge_lanes[edge]):
                rows.append((f"{edge}_{index}", "approach", leg, info.edge_speed_mps[edge], info.edge_length_m[edge]))
    for leg, edge in info.exit_edges.items():
        for index in range(info.edge_lanes[edge]):
            rows.append((f"{edge}_{index}", "exit", leg, info.edge_speed_mps[edge], info.edge_length_m[edge]))
    for leg, edges in info.feeder_edges.items():
        for edge in edges:
            for index in range(info.edge_lanes[edge]):
                rows.append((f"{edge}_{index}", "feeder", leg, info.edge_speed_mps[edge], info.edge_length_m[edge]))
    return pl.DataFrame(
        rows, schema={"lane": pl.String, "segment": pl.String, "leg": pl.String, "lane_speed": pl.Float64, "lane_length": pl.Float64},
        orient="row",
    )


#: SSM values at or beyond this magnitude are SUMO's "undefined" sentinel, not measurements.
INVALID_SSM = 1e300

#: Minimum TTC (s) below which a conflict counts as severe (``ttc_severe``). SUMO's SSM device
#: records a conflict below 3 s (its default TTC threshold); 1.5 s is the usual line between
#: ordinary and serious conflicts (Van der Horst 1990; the FHWA Surrogate Safety Assessment
#: Model, Gettman et al. 2008, reports TTC ≤ 1.5 s as its default conflict threshold).
SEVERE_TTC_S = 1.5

#: SUMO's SSM device records a conflict when its TTC falls below 3 s (the device's default
#: ``--device.ssm.thresholds``, which ecorust does not change) *or* its DRAC or PET crosses their
#: thresholds; a conflict recorded for DRAC or PET may carry any TTC (tens of seconds, or ~10¹⁵ s
#: at a near-zero closing speed). ``ttc_min_s`` averages only the TTCs up to this threshold.
SSM_TTC_THRESHOLD_S = 3.0


def _defined_ttc(conflicts: pl.DataFrame) -> np.ndarray:
    """The minimum TTCs (s) of the conflicts of :func:`read_ssm` that have one (undefined ones are NaN there)."""
    ttc = conflicts["ttc_s"].fill_nan(None).drop_nulls().to_numpy().astype(float)
    return ttc[np.isfinite(ttc)]


def mean_conflict_ttc(conflicts: pl.DataFrame, threshold_s: float = SSM_TTC_THRESHOLD_S) -> float:
    """Mean minimum TTC (s) of the conflicts whose TTC is defined and at most ``threshold_s`` (NaN: none)."""
    if not conflicts.height:
        return math.nan
    ttc = _defined_ttc(conflicts)
    ttc = ttc[ttc <= threshold_s]
    return float(ttc.mean()) if len(ttc) else math.nan


def encounters(conflicts: pl.DataFrame) -> pl.DataFrame:
    """One row per conflict: SUMO's SSM device logs a conflict in the output of each equipped vehicle, so with
    every vehicle equipped each appears twice, once with either vehicle as the ego (same begin time). The mirror
    records of one (unordered vehicle pair, begin) are merged: minimum TTC and PET, maximum DRAC, the other
    columns of the first record. A conflict logged by one vehicle only is kept as it is.

    Examples
    --------
    >>> t = pl.DataFrame({"ego": ["a", "b", "a"], "foe": ["b", "a", "c"], "begin": [1.0, 1.0, 5.0],
    ...                   "ttc_s": [0.4, 0.4, 2.0], "drac_mps2": [3.5, 3.1, 0.2], "pet_s": [float("nan")] * 3})
    >>> encounters(t).select("ego", "foe", "ttc_s", "drac_mps2").rows()
    [('a', 'b', 0.4, 3.5), ('a', 'c', 2.0, 0.2)]
    """
    if not conflicts.height:
        return conflicts
    merged = {"ttc_s": "min", "pet_s": "min", "drac_mps2": "max"}
    aggregations = [
        getattr(pl.col(c).fill_nan(None), merged[c])().fill_null(float("nan")).alias(c) if c in merged
        else pl.col(c).first()
        for c in conflicts.columns if c != "begin"
    ]
    return (conflicts.with_columns(_a=pl.min_horizontal("ego", "foe"), _b=pl.max_horizontal("ego", "foe"))
            .group_by("_a", "_b", "begin", maintain_order=True)
            .agg(*aggregations)
            .select(conflicts.columns))


def severe_conflicts(conflicts: pl.DataFrame, threshold_s: float = SEVERE_TTC_S) -> int:
    """Number of conflicts of :func:`read_ssm` whose minimum TTC is defined and below ``threshold_s``."""
    if not conflicts.height:
        return 0
    return int((_defined_ttc(conflicts) < threshold_s).sum())


def read_ssm(path: Path | None) -> pl.DataFrame:
    """Conflicts of a SUMO SSM output file: ``ego, foe, begin, ttc_time, ttc_s, drac_mps2, pet_s``."""
    schema = {"ego": pl.String, "foe": pl.String, "begin": pl.Float64, "ttc_time": pl.Float64,
              "ttc_s": pl.Float64, "drac_mps2": pl.Float64, "pet_s": pl.Float64}
    if path is None or not path.exists():
        return pl.DataFrame(schema=schema)

    def number(element: ET.Element | None, attribute: str) -> float:
        if element is None:
            return math.nan
        value = element.get(attribute, "NA")
        try:
            number = float(value)
        except ValueError:
            return math.nan
        # Undefined measures: "NA", or SUMO's INVALID_DOUBLE (±DBL_MAX) as a number (seen for
        # PET), which would overflow every mean it enters.
        return number if math.isfinite(number) and abs(number) < INVALID_SSM else math.nan

    rows = []
    for _, element in ET.iterparse(path):
        if element.tag != "conflict":
            continue
        ttc = element.find("minTTC")
        rows.append((
            element.get("ego", ""), element.get("foe", ""), number(element, "begin"),
            number(ttc, "time"), number(ttc, "value"), number(element.find("maxDRAC"), "value"),
            number(element.find("PET"), "value"),
        ))
        element.clear()
    return pl.DataFrame(rows, schema=schema, orient="row")


def build_result(
    scenario, info: NetworkInfo, demand, raw, controller, seed: int, *,
    conditions: pl.DataFrame | None = None, suite: Any = "neuralmoves", score_emissions: bool = True,
) -> SimulationResult:
    """Trajectories and metrics from the raw outputs of a run."""
    dt = scenario.step_s
    warmup = scenario.warmup_s
    end = raw.end_s
    window = max(end - warmup, dt)
    vehicles = demand.vehicles
    lanes = _lane_lookup(info)
    attributes = vehicles.select(
        "vehicle_id", "vehicle_class", "fuel", "model_year", "eco", "length_m", "origin",
        pl.col("speed_limit_mps").alias("origin_speed"),
    )
    fcd = raw.fcd
    if fcd.height:
        fcd = fcd.select(
            pl.col("timestep_time").alias("t"),
            pl.col("vehicle_id"),
            pl.col("vehicle_speed").cast(pl.Float64).alias("speed"),
            pl.col("vehicle_acceleration").cast(pl.Float64).alias("accel"),
            pl.col("vehicle_lane").alias("lane"),
            pl.col("vehicle_pos").cast(pl.Float64).alias("pos"),
            (pl.col("vehicle_slope").cast(pl.Float64).radians().tan() * 100.0).alias("grade"),
        ).filter(pl.col("t") >= warmup)
    else:
        fcd = pl.DataFrame(schema={"t": pl.Float64, "vehicle_id": pl.String, "speed": pl.Float64, "accel": pl.Float64,
                                   "lane": pl.String, "pos": pl.Float64, "grade": pl.Float64})
    fcd = fcd.join(lanes, on="lane", how="left").join(attributes, on="vehicle_id", how="left")
    fcd = fcd.with_columns(
        segment=pl.when(pl.col("lane").str.starts_with(":TL_")).then(pl.lit("junction")).otherwise(pl.col("segment")),
        leg=pl.when(pl.col("lane").str.starts_with(":TL_")).then(pl.col("origin")).otherwise(pl.col("leg")),
        lane_speed=pl.when(pl.col("lane").str.starts_with(":TL_")).then(pl.col("origin_speed")).otherwise(pl.col("lane_speed")),
    )
    modeled = fcd.filter(pl.col("segment").is_in(["approach", "junction", "exit"])).sort("vehicle_id", "t")
    controls = bool(getattr(controller, "controls_vehicles", True))
    trajectories = modeled.select(
        pl.lit(scenario.key).alias("scenario_key"),
        "vehicle_id",
        "t",
        "speed",
        "accel",
        "grade",
        pl.col("vehicle_class").cast(pl.Int32),
        "fuel",
        pl.col("model_year").cast(pl.Int32),
        (pl.col("eco") & pl.lit(controls)).alias("controlled"),
        "segment",
        "leg",
    )

    # Throughput: first step on an outgoing approach inside the window.
    exits = modeled.filter(pl.col("segment") == "exit").group_by("vehicle_id").agg(pl.col("t").min().alias("t_exit"))
    throughput = int(exits.filter(pl.col("t_exit") > warmup).height)

    # Downstream queue ratio per outgoing leg.
    halting = modeled.filter((pl.col("segment") == "exit") & (pl.col("speed") < HALT_MPS))
    queue_lane = halting.group_by("t", "lane", "leg").agg(
        ((pl.col("lane_length").first() - (pl.col("pos") - pl.col("length_m")).min()) / pl.col("lane_length").first()).alias("ratio")
    )
    steps = max(1, int(round(window / dt)))
    queue_leg = queue_lane.group_by("t", "leg").agg(pl.col("ratio").max().clip(0.0, 1.0))
    queue_stats = queue_leg.group_by("leg").agg(
        (pl.col("ratio").sum() / steps).alias("queue_ratio_mean"), pl.col("ratio").max().alias("queue_ratio_max")
    )

    # Upstream waiting including insertion delay.
    trip = raw.tripinfo
    if trip.height:
        trip = trip.select(
            pl.col("tripinfo_id").alias("vehicle_id"),
            pl.col("tripinfo_depart").cast(pl.Float64, strict=False).alias("actual_depart_s"),
            pl.col("tripinfo_arrival").cast(pl.Float64, strict=False).alias("arrival_s"),
        )
    else:
        trip = pl.DataFrame(schema={"vehicle_id": pl.String, "actual_depart_s": pl.Float64, "arrival_s": pl.Float64})
    vehicles_out = vehicles.join(trip, on="vehicle_id", how="left").with_columns(
        actual_depart_s=pl.when(pl.col("actual_depart_s") >= 0).then(pl.col("actual_depart_s")).otherwise(None),
        arrival_s=pl.when(pl.col("arrival_s") >= 0).then(pl.col("arrival_s")).otherwise(None),
    )
    in_window = vehicles_out.filter((pl.col("depart_s") >= warmup) & (pl.col("depart_s") < end))
    insertion = in_window.with_columns(
        insertion_wait=(pl.col("actual_depart_s").fill_null(end).clip(upper_bound=end) - pl.col("depart_s")).clip(lower_bound=0.0)
    )
    feeder_wait = (
        fcd.filter((pl.col("segment") == "feeder") & (pl.col("speed") < HALT_MPS))
        .group_by("vehicle_id").agg((pl.len() * dt).alias("feeder_wait"))
    )
    upstream = insertion.join(feeder_wait, on="vehicle_id", how="left").with_columns(
        wait=pl.col("insertion_wait") + pl.col("feeder_wait").fill_null(0.0)
    )
    upstream_leg = upstream.group_by(pl.col("origin").alias("leg")).agg(
        pl.col("wait").mean().alias("upstream_wait_s"), (pl.len() / window * 3600.0).alias("inflow_vph")
    )

    # Travel time, delay, stops per complete traversal.
    per_vehicle = modeled.with_columns(
        delay=dt * (1.0 - (pl.col("speed") / pl.col("lane_speed")).clip(upper_bound=1.0)),
        stop=(pl.col("speed") < HALT_MPS) & (pl.col("speed").shift(1).over("vehicle_id") >= HALT_MPS),
    ).group_by("vehicle_id").agg(
        pl.col("t").min().alias("first"), pl.col("t").max().alias("last"),
        pl.col("segment").first().alias("first_segment"), pl.col("segment").last().alias("last_segment"),
        pl.col("delay").sum(), pl.col("stop").sum().alias("stops"),
        pl.col("accel").min().alias("min_accel"),
    )
    complete = per_vehicle.filter(
        (pl.col("first") > warmup) & (pl.col("first_segment") == "approach") & (pl.col("last") < end - dt - 1e-9)
        & (pl.col("last_segment") == "exit")
    )
    vehicles_out = vehicles_out.with_columns(complete=pl.col("vehicle_id").is_in(complete["vehicle_id"].implode()))

    # Tuning objective: delay on approach + junction plus insertion delay.
    approach_delay = modeled.filter(pl.col("segment").is_in(["approach", "junction"])).select(
        (dt * (1.0 - (pl.col("speed") / pl.col("lane_speed")).clip(upper_bound=1.0))).sum()
    ).item()
    seen = modeled.filter(pl.col("segment").is_in(["approach", "junction"]))["vehicle_id"].n_unique()
    pending = int(insertion.filter(pl.col("actual_depart_s").is_null()).height)
    tuning_delay = (float(approach_delay or 0.0) + float(insertion["insertion_wait"].sum())) / max(1, seen + pending)

    def mean(frame: pl.DataFrame, column: str) -> float:
        return float(frame[column].mean()) if frame.height else math.nan

    counters = raw.counters
    # SUMO inserts a vehicle at the first step starting at or after its departure time, so the
    # vehicles due by the end are those departing up to the start of the last step.
    loaded = int(vehicles.filter(pl.col("depart_s") <= end - dt + 1e-9).height)
    arrived = int(vehicles_out["arrival_s"].is_not_null().sum())
    metrics: dict[str, float] = {
        "throughput_veh": float(throughput),
        "throughput_vph": throughput / window * 3600.0,
        "queue_ratio_mean": float(queue_stats["queue_ratio_mean"].max()) if queue_stats.height else 0.0,
        "queue_ratio_max": float(queue_stats["queue_ratio_max"].max()) if queue_stats.height else 0.0,
        "upstream_wait_s": mean(upstream, "wait") if upstream.height else 0.0,
        "travel_time_s": float((complete["last"] - complete["first"] + dt).mean()) if complete.height else math.nan,
        "delay_s": mean(complete, "delay"),
        "stops": mean(complete, "stops"),
        "completed_vehicles": float(complete.height),
        "vehicles_observed": float(per_vehicle.height),
        "tuning_delay_s": tuning_delay,
        "vehicles_loaded": float(loaded),
        "vehicles_arrived": float(arrived),
        "vehicles_running": float(counters.get("vehicles_running", 0)),
        "vehicles_pending": float(counters.get("vehicles_pending", 0)),
        "deceleration_rate_mps2": float(-per_vehicle["min_accel"].clip(upper_bound=0.0).mean()) if per_vehicle.height else math.nan,
        "eco_share": float(vehicles["eco"].mean()) if vehicles.height else 0.0,
    }

    approaches = pl.DataFrame({"leg": sorted(info.legs)}).join(upstream_leg, on="leg", how="left").join(
        queue_stats, on="leg", how="left"
    ).with_columns(
        pl.col("inflow_vph").fill_null(0.0), pl.col("queue_ratio_mean").fill_null(0.0), pl.col("queue_ratio_max").fill_null(0.0)
    ).select("leg", "inflow_vph", "queue_ratio_mean", "queue_ratio_max", "upstream_wait_s")

    # Safety.
    conflicts = read_ssm(raw.ssm_file).filter(pl.col("begin") >= warmup)
    if conflicts.height:
        speeds = fcd.select("vehicle_id", "t", "speed")
        conflicts = (
            conflicts.with_columns(pl.col("ttc_time").fill_nan(pl.col("begin")).alias("at"))
            .join(speeds.rename({"vehicle_id": "ego", "speed": "ego_speed", "t": "at"}), on=["ego", "at"], how="left")
            .join(speeds.rename({"vehicle_id": "foe", "speed": "foe_speed", "t": "at"}), on=["foe", "at"], how="left")
            .with_columns(
                max_speed_mps=pl.max_horizontal("ego_speed", "foe_speed"),
                speed_difference_mps=(pl.col("ego_speed") - pl.col("foe_speed")).abs(),
            )
            .drop("at", "ego_speed", "foe_speed")
        )
    else:
        conflicts = conflicts.with_columns(max_speed_mps=pl.lit(None, pl.Float64), speed_difference_mps=pl.lit(None, pl.Float64))

    distinct = encounters(conflicts)  # the device logs each conflict once per vehicle: count it once

    def nanmean(column: str) -> float:
        if not distinct.height:
            return math.nan
        values = distinct[column].drop_nulls().to_numpy().astype(float)
        values = values[np.isfinite(values)]
        return float(values.mean()) if len(values) else math.nan

    metrics.update(
        conflicts=float(distinct.height),
        ttc_min_s=mean_conflict_ttc(distinct),
        ttc_severe=float(severe_conflicts(distinct)),
        pet_s=nanmean("pet_s"),
        drac_max_mps2=nanmean("drac_mps2"),
        max_speed_mps=nanmean("max_speed_mps"),
        speed_difference_mps=nanmean("speed_difference_mps"),
    )

    emissions = None
    if score_emissions and trajectories.height:
        emissions = score_co2(trajectories, conditions, suite, dt, complete["vehicle_id"])
    return SimulationResult(
        scenario_key=scenario.key,
        controller=getattr(controller, "name", str(controller)),
        seed=seed,
        trajectories=trajectories,
        metrics=metrics,
        approaches=approaches,
        emissions=emissions,
        conflicts=conflicts,
        vehicles=vehicles_out,
    )


def complete_vehicle_ids(result: SimulationResult) -> pl.Series:
    """Ids of the vehicles of ``result`` that completed the traversal inside the measured window."""
    vehicles = result.vehicles
    if not vehicles.height or "complete" not in vehicles.columns:
        return pl.Series("vehicle_id", [], dtype=pl.String)
    return vehicles.filter(pl.col("complete"))["vehicle_id"].cast(pl.String)


def co2_per_vehicle(scored: pl.DataFrame, complete: pl.Series | Sequence[str], by: Sequence[str] = ("condition",)) -> pl.DataFrame:
    """CO2 per vehicle: the one definition (module docstring; DESIGN §3 "CO2 per vehicle").

    Parameters
    ----------
    scored
        One row per (vehicle, group): ``vehicle_id``, ``co2_g`` (grams over the vehicle's steps
        on the approach, junction and departure) and the ``by`` columns — what
        ``suite.score(trajectories, conditions, by=["vehicle_id"])`` returns.
    complete
        Ids of the vehicles that completed the traversal inside the measured window
        (:func:`complete_vehicle_ids`).
    by
        Group columns (``condition``; the assessment adds ``suite`` and ``powertrain``).

    Returns
    -------
    polars.DataFrame
        ``by``, ``co2_g`` (all vehicles), ``co2_g_per_vehicle`` (mean over the complete
        vehicles; null when none completed), ``vehicles_complete``, ``vehicles_seen``.

    Examples
    --------
    >>> scored = pl.DataFrame({"vehicle_id": ["a", "b", "c"], "condition": ["c0"] * 3, "co2_g": [100.0, 140.0, 30.0]})
    >>> co2_per_vehicle(scored, ["a", "b"]).select("co2_g", "co2_g_per_vehicle", "vehicles_complete").row(0)
    (270.0, 120.0, 2)
    """
    by = list(by)
    ids = complete if isinstance(complete, pl.Series) else pl.Series("vehicle_id", list(complete), dtype=pl.String)
    is_complete = pl.col("vehicle_id").cast(pl.String).is_in(ids.cast(pl.String).implode())
    return (
        scored.group_by(by, maintain_order=True)
        .agg(
            co2_g=pl.col("co2_g").sum(),
            co2_g_per_vehicle=pl.col("co2_g").filter(is_complete).mean(),
            vehicles_complete=is_complete.sum().cast(pl.Int64),
            vehicles_seen=pl.col("vehicle_id").n_unique().cast(pl.Int64),
        )
    )


def run_co2_per_vehicle(result: SimulationResult, condition: str | None = None) -> float:
    """A scored run's CO2 per vehicle (g) at ``condition`` (default: its first condition); NaN when unscored."""
    emissions = result.emissions
    if result.failed or emissions is None or not emissions.height:
        return math.nan
    if condition is not None:
        emissions = emissions.filter(pl.col("condition") == condition)
        if not emissions.height:
            return math.nan
    value = emissions["co2_g_per_vehicle"][0]
    return math.nan if value is None else float(value)


def score_co2(
    trajectories: pl.DataFrame, conditions: pl.DataFrame | None, suite: Any, dt: float, complete: pl.Series | None = None,
    mode: str = "exact",
) -> pl.DataFrame:
    """CO2 per emission condition, scored in one pass of :mod:`ecorust.emissions`.

    Returns
    -------
    polars.DataFrame
        ``condition``, ``co2_g`` (all vehicle-steps on the modeled approaches),
        ``co2_g_per_vehicle`` (:func:`co2_per_vehicle`: mean over the vehicles that traversed
        the modeled approaches entirely inside the window; comparable across controllers),
        ``co2_g_per_vehicle_seen`` (``co2_g`` over every vehicle seen), ``vehicles_complete``.
    """
    from ecorust.emissions import DEFAULT_CONDITIONS, load_suite

    if isinstance(suite, str):
        suite = load_suite(suite)
    conditions = conditions if conditions is not None else DEFAULT_CONDITIONS
    scored = suite.score(trajectories, conditions, mode=mode, by=["vehicle_id"], dt=dt)
    complete_ids = complete if complete is not None else pl.Series("vehicle_id", [], dtype=pl.String)
    table = co2_per_vehicle(scored, complete_ids, by=["condition"])
    return table.with_columns(
        co2_g_per_vehicle_seen=pl.col("co2_g") / pl.col("vehicles_seen").clip(lower_bound=1)
    ).select("condition", "co2_g", "co2_g_per_vehicle", "co2_g_per_vehicle_seen", "vehicles_complete")
