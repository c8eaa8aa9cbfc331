"""Simulation scenarios: one intersection's legs plus the dynamic factors of a run.

A :class:`Scenario` is everything a simulation depends on (DESIGN §1 "simulation key"): the legs
with their hourly demand, the signal plan, the penetration rate of eco-driving vehicles and the
run settings. Constructors:

- :func:`scenario_from_approaches` — rows of the approach table (one intersection) × demand hour;
- :func:`pair_scenarios` — the study's decomposition into non-conflicting (incoming, outgoing)
  pairs, one environment each;
- :func:`training_scenario` — a synthetic environment from a training-grid row;
- :func:`load_intersection` — IntersectionZoo's own network of one intersection.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import polars as pl

from ecorust.datasets import load_dataset
from ecorust.datasets.intersectionzoo import assign_inflows, read_inflows
from ecorust.datasets.schema import normalise_approach_table
from ecorust import conventions
from ecorust.exceptions import ConfigError, DataError
from ecorust.sumo.network import MAX_LANE_LENGTH_M, Leg, leg_angles, leg_geometry
from ecorust.sumo.signal import SignalPlan, default_plan, group_legs

logger = logging.getLogger(__name__)

__all__ = [
    "Scenario",
    "PEAK_SHARE",
    "OFFPEAK_SHARE",
    "SATURATION_VPH_PER_LANE",
    "hourly_inflow",
    "scenario_from_approaches",
    "pair_scenarios",
    "training_scenario",
    "dataset_scenario",
    "load_intersection",
]

#: Peak-hour share of AADT (DESIGN §4), re-exported from :mod:`ecorust.conventions`.
PEAK_SHARE = conventions.PEAK_SHARE
#: Off-peak-hour share of AADT (DESIGN §4), re-exported from :mod:`ecorust.conventions`.
OFFPEAK_SHARE = conventions.OFF_PEAK_SHARE
#: Cap on the hourly demand per lane (veh/h/lane). IntersectionZoo caps at 900; it is also about
#: the capacity of a signalised lane at g/C ≈ 0.5 under the HCM base saturation flow of
#: 1,900 veh/h of green, so higher demand would only grow the insertion queue.
SATURATION_VPH_PER_LANE = 900.0


@dataclass(frozen=True)
class Scenario:
    """Everything one simulation depends on.

    Parameters
    ----------
    key
        Simulation key (names the run in results and errors).
    legs
        Legs of the control-active intersection with their demand.
    signal
        Fixed-time plan of ``TL``; ``None`` keeps the network's own program (prebuilt networks).
    penetration
        Share of eco-driving vehicles, 0–1, drawn per vehicle.
    step_s
        SUMO step length (s).
    warmup_steps
        Steps excluded from trajectories and metrics.
    horizon_steps
        Measured steps after the warm-up.
    turn_share_per_lane
        Share of an approach's inflow that turns per lane permitting the turn (DESIGN §4: 5 %).
    side_street_share
        Share of an approach's inflow entering the ghost from its side streets (the rest comes
        straight through the ghost).
    straight_only
        Send every vehicle straight where a straight movement exists (single-phase training
        classes).
    net_file
        A prebuilt network (IntersectionZoo) instead of building one from ``legs``.
    vehicle_mix
        Vehicle-mix CSV (default ``data/vehicles/vehicle_mix.csv``).
    idm_source
        IDM parameter source (see :func:`ecorust.sumo.vehicles.load_idm_distribution`).
    context
        Free-form descriptors kept with the results (city, intersection id, hour, ...).
    yield_to_lane_changes
        Where a vehicle's strategic lane change (one its route needs) is blocked by controlled
        vehicles on the target lane (SUMO's blocking followers), those followers are released to
        SUMO for the step, so that its cooperative lane changing (slow down, leave a gap) applies
        to them as to a human driver; a set speed would ignore it. Off reproduces runs before
        2026-12-24, in which a queue of controlled vehicles could lock a vehicle out of its turn
        lane for the rest of the run (issue-13 note, session 12).
    lift_accel_limit
        While a controller commands a vehicle, its SUMO ``accel`` is raised to the controller's bound
        (:attr:`Simulation.accel_bounds_mps2`, 2 m/s²), and restored when SUMO drives it again. SUMO's safe
        speed, which stays on, is the car-following model's next speed, and under IDM that never
        accelerates faster than the type's ``accel`` (0.745 m/s² for the calibrated cars): without the lift a
        commanded acceleration above it is not executed. Off reproduces runs before 2026-12-24, in which
        controlled vehicles accelerated no faster than the human IDM (issue-13 note, session 17).
    """

    key: str
    legs: tuple[Leg, ...]
    signal: SignalPlan | None = None
    penetration: float = 0.0
    step_s: float = 0.5
    warmup_steps: int = 50
    horizon_steps: int = 1500
    turn_share_per_lane: float = 0.05
    side_street_share: float = 0.1
    straight_only: bool = False
    net_file: Path | None = None
    vehicle_mix: Path | None = None
    idm_source: str | None = None
    context: Mapping[str, Any] = field(default_factory=dict)
    yield_to_lane_changes: bool = True
    lift_accel_limit: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.penetration <= 1.0:
            raise ConfigError(f"scenario `{self.key}`: penetration must be 0–1, got `{self.penetration}`")
        if self.step_s <= 0 or self.warmup_steps < 0 or self.horizon_steps <= 0:
            raise ConfigError(f"scenario `{self.key}`: need step_s > 0, warmup_steps ≥ 0, horizon_steps > 0")
        if not 0.0 <= self.side_street_share <= 1.0 or not 0.0 <= self.turn_share_per_lane <= 0.5:
            raise ConfigError(f"scenario `{self.key}`: side_street_share must be 0–1, turn_share_per_lane 0–0.5")

    @property
    def duration_s(self) -> float:
        """Simulated time including the warm-up (s)."""
        return (self.warmup_steps + self.horizon_steps) * self.step_s

    @property
    def warmup_s(self) -> float:
        """End of the warm-up (s)."""
        return self.warmup_steps * self.step_s

    def with_inflow_scaled(self, factor: float) -> Scenario:
        """The same scenario with every leg's inflow multiplied by ``factor`` (for the r% test)."""
        legs = tuple(replace(leg, inflow_vph_per_lane=leg.inflow_vph_per_lane * factor) for leg in self.legs)
        return replace(self, legs=legs, key=f"{self.key}@x{factor:g}")

    def leg(self, name: str) -> Leg:
        """The leg called ``name``."""
        for leg in self.legs:
            if leg.name == name:
                return leg
        raise ConfigError(f"scenario `{self.key}` has no leg `{name}`")


def hourly_inflow(aadt_per_lane: float, hour: str | float = "peak", saturation: float = SATURATION_VPH_PER_LANE) -> float:
    """Hourly inflow per lane (veh/h/lane) from AADT per lane.

    Parameters
    ----------
    aadt_per_lane
        Annual average daily traffic per lane (veh/day/lane).
    hour
        ``"peak"`` (8.4 % of AADT), ``"off_peak"`` (5.5 %; also spelt ``offpeak``) or a share in (0, 1].
    saturation
        Cap (veh/h/lane).

    Examples
    --------
    >>> hourly_inflow(5000, "peak")
    420.0
    >>> hourly_inflow(20000, "peak")
    900.0
    """
    if isinstance(hour, str):
        share = conventions.HOUR_SHARES[conventions.hour_name(hour)]
    else:
        share = float(hour)
        if not 0.0 < share <= 1.0:
            raise ConfigError(f"hour share must be in (0, 1], got `{hour}`")
    if aadt_per_lane is None or not math.isfinite(aadt_per_lane) or aadt_per_lane < 0:
        raise DataError(f"aadt_per_lane must be a number ≥ 0, got `{aadt_per_lane}`")
    return round(min(aadt_per_lane * share, saturation), 6)


def _get(row: Mapping[str, Any], names: tuple[str, ...], what: str, default: Any = None) -> Any:
    for name in names:
        if name in row and row[name] is not None:
            return row[name]
    if default is not None:
        return default
    raise ConfigError(f"{what}: none of the columns {list(names)} is present")


def scenario_from_approaches(
    approaches: pl.DataFrame,
    *,
    hour: str | float = "peak",
    penetration: float = 0.0,
    key: str | None = None,
    signal: SignalPlan | None = None,
    cycle_s: float = 90.0,
    saturation_vph_per_lane: float = SATURATION_VPH_PER_LANE,
    **settings: Any,
) -> Scenario:
    """A scenario from the approach-table rows of one intersection.

    Parameters
    ----------
    approaches
        Rows of one intersection in the approach-table schema (DESIGN §3): ``approach``,
        ``num_lane``, ``lane_length``, ``speed_limit``, ``slope``, ``aadt_per_lane``,
        ``signal_time_ratio``, ``phase_count``. Outgoing-only legs (``num_lane == 0``) get as
        many outgoing lanes as the widest incoming leg; other legs as many as they have
        incoming. Lane lengths are capped at 750 m.
    hour
        Demand hour: ``"peak"``, ``"off_peak"`` or a share of AADT.
    penetration
        Share of eco-driving vehicles (0–1).
    key
        Simulation key; default ``<city>/<intersection_id>/<hour>/p<penetration>``.
    signal
        Signal plan; default :func:`ecorust.sumo.signal.default_plan`.
    cycle_s
        Cycle used to turn ``signal_time_ratio`` into greens.
    saturation_vph_per_lane
        Demand cap (veh/h/lane).
    **settings
        Further :class:`Scenario` fields (``horizon_steps``, ``warmup_steps``, ...).

    Raises
    ------
    DataError
        A needed column is missing or a value is invalid (message names the row).
    """
    required = {"approach", "num_lane", "lane_length", "speed_limit"}
    missing = required - set(approaches.columns)
    if missing:
        raise DataError(f"approach rows lack columns {sorted(missing)}")
    if approaches.height < 2:
        raise DataError(f"an intersection needs at least 2 approach rows, got {approaches.height}")
    rows = approaches.sort("approach").to_dicts()
    widest = max(int(row["num_lane"] or 0) for row in rows)
    legs = []
    angles = leg_angles(len(rows))
    for index, row in enumerate(rows):
        name = str(row["approach"])
        lanes_in = int(row["num_lane"] or 0)
        aadt = row.get("aadt_per_lane")
        if lanes_in > 0 and aadt is None:
            raise DataError(
                f"approach `{name}` of intersection `{row.get('intersection_id')}`: column `aadt_per_lane` is null; impute it first (`ecorust impute`)"
            )
        try:
            leg = Leg(
                name=name,
                num_lane_in=lanes_in,
                num_lane_out=lanes_in if lanes_in > 0 else max(1, widest),
                lane_length_m=min(float(row["lane_length"]), MAX_LANE_LENGTH_M),
                speed_limit_mps=float(row["speed_limit"]),
                slope=float(row.get("slope") or 0.0),
                angle_deg=angles[index],
                phase_count=int(row.get("phase_count") or 1),
                signal_time_ratio=float(row.get("signal_time_ratio") or 0.0),
                inflow_vph_per_lane=hourly_inflow(float(aadt), hour, saturation_vph_per_lane) if lanes_in > 0 else 0.0,
            )
            leg.validate()
        except ConfigError as error:
            raise DataError(f"intersection `{row.get('intersection_id')}`, {error}") from error
        legs.append(leg)
    first = rows[0]
    if key is None:
        key = f"{first.get('city', 'city')}/{first.get('intersection_id', '?')}/{hour}/p{penetration:g}"
    plan = signal if signal is not None else default_plan(legs, cycle_s=cycle_s)
    context = {"city": first.get("city"), "intersection_id": first.get("intersection_id"), "hour": hour}
    return Scenario(key=key, legs=tuple(legs), signal=plan, penetration=penetration, context=context, **settings)


def pair_scenarios(scenario: Scenario) -> list[Scenario]:
    """The study's decomposition into (incoming, outgoing) pair environments.

    For every leg with incoming lanes, one environment holds that approach with its ghost and
    the outgoing leg opposite it (or, at a T-junction stem, the outgoing leg with the most
    lanes) with its downstream ghost; all its demand goes to that outgoing leg. The signal at
    ``TL`` reproduces the leg's timing in the full plan: its through green, a yellow, and an
    all-red for the rest of the cycle, with the same offset (shifted so the green starts where
    it starts in the full cycle).

    Raises
    ------
    ConfigError
        The scenario has no signal plan.
    """
    if scenario.signal is None:
        raise ConfigError(f"scenario `{scenario.key}` has no signal plan: pair environments need one")
    plan = scenario.signal
    defaults = leg_angles(len(scenario.legs))
    angle = {leg.name: (leg.angle_deg if leg.angle_deg is not None else defaults[i]) for i, leg in enumerate(scenario.legs)}
    pairs = []
    for leg in scenario.legs:
        if leg.num_lane_in == 0:
            continue
        outgoing = [other for other in scenario.legs if other.name != leg.name and other.num_lane_out > 0]
        if not outgoing:
            continue
        target = min(outgoing, key=lambda other: (abs((angle[leg.name] - angle[other.name]) % 360 - 180), -other.num_lane_out))
        if abs((angle[leg.name] - angle[target.name]) % 360 - 180) > 45:
            target = max(outgoing, key=lambda other: other.num_lane_out)
        # Start of this leg's through green within the full cycle.
        lefts = plan.left_greens_s or (0.0,) * len(plan.groups)
        start = 0.0
        group_index = plan.group_of(leg.name)
        for index in range(group_index):
            start += plan.greens_s[index] + plan.yellow_s + (lefts[index] + plan.yellow_s if lefts[index] > 0 else 0.0)
        if lefts[group_index] > 0:
            start += lefts[group_index] + plan.yellow_s
        green = plan.greens_s[group_index]
        pair_plan = SignalPlan(
            groups=((leg.name,),),
            greens_s=(green,),
            yellow_s=plan.yellow_s,
            all_red_s=max(plan.cycle_s - green - plan.yellow_s, 1.0),
            offset_s=(plan.offset_s - start) % plan.cycle_s,
        )
        legs = (
            replace(leg, num_lane_out=0),
            replace(target, num_lane_in=0, inflow_vph_per_lane=0.0),
        )
        pairs.append(
            replace(
                scenario,
                key=f"{scenario.key}/pair-{leg.name}{target.name}",
                legs=legs,
                signal=pair_plan,
                net_file=None,
                context={**dict(scenario.context), "pair": f"{leg.name}{target.name}"},
            )
        )
    return pairs


def training_scenario(row: Mapping[str, Any], *, penetration: float | None = None, key: str | None = None, **settings: Any) -> Scenario:
    """A synthetic 4-leg environment from a training-grid row (DESIGN §4).

    Parameters
    ----------
    row
        Columns (aliases accepted): ``inflow_vph`` | ``inflow`` (veh/h per lane),
        ``lane_length_m`` | ``lane_length`` (m), ``speed_limit_mps`` | ``speed_limit`` (m/s),
        ``green_s`` | ``green`` (s), ``red_s`` | ``red`` (s), ``offset`` (0–1 of the cycle),
        ``num_lane`` | ``num_lanes`` | ``lane_count``, ``phase_count`` | ``num_phases``, and
        optionally ``penetration``.
    penetration
        Overrides the row's penetration (default 1.0 when the row has none).
    key
        Simulation key; default built from the row values.
    **settings
        Further :class:`Scenario` fields.

    Notes
    -----
    All four approaches get the row's lanes, length, speed limit and inflow. Legs A/C (the
    "main" approaches) see ``green_s`` of green, a 3 s yellow and ``red_s`` of red; B/D get
    the complementary green ``red_s − 3`` s. ``offset`` shifts the program by ``offset × cycle``.
    Phase class 1 sends all traffic straight (no turning conflicts); classes ≥ 2 add turning
    traffic (5 % per turn lane) with permissive left turns.

    Raises
    ------
    ConfigError
        A needed column is missing or out of range.
    """
    what = "training-grid row"
    inflow = float(_get(row, ("inflow_vph", "inflow", "inflow_vph_per_lane"), what))
    length = float(_get(row, ("lane_length_m", "lane_length"), what))
    speed = float(_get(row, ("speed_limit_mps", "speed_limit"), what))
    green = float(_get(row, ("green_s", "green", "green_phase_s"), what))
    red = float(_get(row, ("red_s", "red", "red_phase_s"), what))
    offset = float(_get(row, ("offset", "signal_offset"), what, default=0.0))
    lanes = int(_get(row, ("num_lane", "num_lanes", "lane_count", "lanes"), what))
    phases = int(_get(row, ("phase_count", "num_phases", "phases"), what))
    if penetration is None:
        penetration = float(_get(row, ("penetration", "adoption"), what, default=1.0))
    if not 0.0 <= offset <= 1.0:
        raise ConfigError(f"{what}: offset must be 0–1, got `{offset}`")
    if red <= 3.0 or green <= 0:
        raise ConfigError(f"{what}: need green_s > 0 and red_s > 3 s, got green `{green}`, red `{red}`")
    legs = tuple(
        Leg(
            name=name, num_lane_in=lanes, num_lane_out=lanes, lane_length_m=min(length, MAX_LANE_LENGTH_M),
            speed_limit_mps=speed, angle_deg=angle, phase_count=phases, inflow_vph_per_lane=inflow,
        )
        for name, angle in zip("ABCD", leg_angles(4))
    )
    groups = group_legs(legs)
    plan = SignalPlan(groups=groups, greens_s=(green, red - 3.0), yellow_s=3.0)
    plan = replace(plan, offset_s=offset * plan.cycle_s)
    if key is None:
        key = (
            f"train/l{lanes}p{phases}/q{inflow:g}-L{length:g}-v{speed:g}-g{green:g}-r{red:g}-o{offset:g}/p{penetration:g}"
        )
    context = {"lanes": lanes, "phases": phases, "green_s": green, "red_s": red, "offset": offset}
    return Scenario(
        key=key, legs=legs, signal=plan, penetration=penetration, straight_only=phases <= 1, context=context, **settings
    )


def dataset_scenario(
    dataset: Any,
    intersection_id: Any,
    *,
    hour: str | float = "peak",
    penetration: float = 0.0,
    network: str = "auto",
    **settings: Any,
) -> Scenario:
    """The scenario of one intersection of a dataset.

    Parameters
    ----------
    dataset
        A dataset name/path (see :func:`ecorust.datasets.load_dataset`) or a loaded ``Dataset``.
    intersection_id
        Its ``intersection_id`` (compared as text).
    hour, penetration
        Demand hour and eco-driving share.
    network
        ``"auto"``: IntersectionZoo's own ``net.net.xml`` when the dataset has one for the
        intersection, else an ecorust network; ``"ecorust"``: always build one;
        ``"intersectionzoo"``: require the published network.
    **settings
        Further :class:`Scenario` fields.

    Raises
    ------
    ConfigError
        Unknown intersection or ``network`` value.
    """
    if network not in ("auto", "ecorust", "intersectionzoo"):
        raise ConfigError(f"network must be `auto`, `ecorust` or `intersectionzoo`, got `{network}`")
    data = load_dataset(dataset) if isinstance(dataset, (str, Path)) else dataset
    rows = data.approaches.filter(pl.col("intersection_id").cast(pl.String) == str(intersection_id))
    if rows.is_empty():
        sample = ", ".join(str(value) for value in data.intersection_ids.head(10).to_list())
        raise ConfigError(f"dataset `{data.name}` has no intersection `{intersection_id}` (first ids: {sample})")
    folder = data.intersection_dir(intersection_id) if hasattr(data, "intersection_dir") else None
    if network == "intersectionzoo" and folder is None:
        raise ConfigError(f"dataset `{data.name}` has no IntersectionZoo network for intersection `{intersection_id}`")
    if folder is not None and network != "ecorust":
        return load_intersection(folder, rows, hour=hour, penetration=penetration, **settings)
    return scenario_from_approaches(rows, hour=hour, penetration=penetration, **settings)


def load_intersection(
    folder: str | Path,
    approaches: pl.DataFrame | None = None,
    *,
    hour: str | float = "peak",
    penetration: float = 0.0,
    key: str | None = None,
    **settings: Any,
):
    """A :class:`~ecorust.sumo.Scenario` on IntersectionZoo's own network of one intersection.

    Parameters
    ----------
    folder
        ``<city>/<intersection_id>`` with ``net.net.xml`` and ``inflows.txt``.
    approaches
        The intersection's rows of the approach table (e.g. from
        :func:`ecorust.datasets.load_dataset`); default: read ``../summary.csv``.
    hour
        ``"peak"``, ``"off_peak"`` or a share of AADT (demand = AADT per lane × share, capped).
    penetration
        Share of eco-driving vehicles.
    key
        Simulation key; default ``<city>/<id>/<hour>/p<penetration>``.
    **settings
        Further :class:`~ecorust.sumo.Scenario` fields.

    Raises
    ------
    DataError
        Missing files, or ``inflows.txt`` disagreeing with the legs.

    Notes
    -----
    Demand uses the network's incoming lane count: the lanes of the approach edge ``<leg>2TL``
    that vehicles drive on before the stop-line turn pocket (``<leg>2TL_intern``). Where
    ``summary.csv`` counts more (it counts the stop-line lanes, pocket included), the summary's
    count would demand more vehicles than the single-lane section can carry and SUMO's insertion
    queue would swallow them; the disagreement is logged as a warning and recorded in the
    scenario's ``context["lane_mismatches"]`` as ``leg: summary→network``. Demand per lane stays
    the AADT per lane of ``inflows.txt``.
    """
    folder = Path(folder)
    net_file = folder / "net.net.xml"
    if not net_file.is_file():
        raise DataError(f"IntersectionZoo intersection `{folder}` has no `net.net.xml`")
    identifier = folder.name
    if approaches is None:
        summary = folder.parent / "summary.csv"
        if not summary.is_file():
            raise DataError(f"`{summary}` not found: pass the intersection's approach rows instead")
        table = normalise_approach_table(pl.read_csv(summary), source=str(summary), city=folder.parent.name)
        approaches = table.filter(pl.col("intersection_id").cast(pl.String) == identifier)
        if approaches.is_empty():
            raise DataError(f"`{summary}` has no rows for intersection `{identifier}`")
    rows = assign_inflows(approaches, read_inflows(folder / "inflows.txt"), source=str(folder / "inflows.txt"))
    geometry = leg_geometry(net_file)
    legs = []
    mismatches = []
    for row in rows.iter_rows(named=True):
        name = str(row["approach"])
        shape = geometry.get(name)
        if shape is None:
            raise DataError(f"`{net_file}` has no ghost junction for leg `{name}`")
        lanes_in = int(row["num_lane"] or 0)
        network_lanes = int(shape.get("lanes_in", lanes_in))
        if lanes_in > 0 and network_lanes != lanes_in:
            mismatches.append(f"{name}: {lanes_in}→{network_lanes}")
            if network_lanes == 0:
                raise DataError(f"`{net_file}` has no incoming edge `{name}2TL` for leg `{name}` ({lanes_in} lanes in the approach table)")
            lanes_in = network_lanes
        legs.append(
            Leg(
                name=name,
                num_lane_in=lanes_in,
                num_lane_out=int(shape["lanes_out"]),
                lane_length_m=min(float(row["lane_length"]), MAX_LANE_LENGTH_M),
                speed_limit_mps=float(row["speed_limit"]),
                slope=float(row.get("slope") or 0.0),
                angle_deg=shape["angle_deg"],
                phase_count=int(row.get("phase_count") or 1),
                signal_time_ratio=float(row.get("signal_time_ratio") or 0.0),
                inflow_vph_per_lane=hourly_inflow(float(row["inflow_aadt_per_lane"]), hour) if lanes_in > 0 else 0.0,
            )
        )
    city = rows["city"][0] if "city" in rows.columns else folder.parent.name
    if key is None:
        key = f"{city}/{identifier}/{hour}/p{penetration:g}"
    context = {"city": city, "intersection_id": identifier, "hour": hour, "network": "intersectionzoo"}
    if mismatches:
        logger.warning(
            "intersection `%s/%s`: approach lanes in the table disagree with `%s` (%s); demand uses the network's "
            "approach-edge lanes", city, identifier, net_file, ", ".join(mismatches),
        )
        context["lane_mismatches"] = ", ".join(mismatches)
    return Scenario(key=key, legs=tuple(legs), signal=None, penetration=penetration, net_file=net_file, context=context, **settings)
