"""The worker task of the main job: simulate one run with SUMO and score its trajectories.

:class:`SimulationTask` is a picklable item of the executor (:mod:`ecorust.executor`);
:func:`run_simulation_task` runs it in a worker process. A worker keeps its libsumo and its loaded
emission suites between tasks (the executor's workers are long-lived), so a task pays for its
own network, demand and run only.

CO2 per vehicle is computed by the one definition of :func:`ecorust.sumo.metrics.co2_per_vehicle`
(complete traversals in the measured window), the same function ``ecorust simulate`` and
:mod:`ecorust.rl.evaluate` use. The same trajectories are re-scored under every emission suite of
the task (a sensitivity analysis costs scoring, not simulation).
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import logging
import shutil
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import polars as pl

from ecorust import conventions

__all__ = ["BASELINE", "SimulationTask", "held_groups", "ice_powertrains", "run_simulation_task"]

BASELINE = "human"
"""The baseline controller: every vehicle driven by the human-driver model."""


@dataclass(frozen=True, kw_only=True)
class SimulationTask:
    """One SUMO run and its scoring: a picklable item of the executor.

    Attributes
    ----------
    run_id
        ``<intersection>/<hour>/p<penetration>/<controller>/s<replicate>/r<increase>``.
    approaches
        The intersection's approach-table rows (AADT imputed).
    intersection_dir
        The IntersectionZoo folder (``net.net.xml``, ``inflows.txt``) whose published network
        is simulated, else ``None`` (ecorust builds the network).
    conditions
        ``(condition id, temperature °C, humidity %)`` scored for every run with ``score``.
    powertrains
        ``(name, electric share, hybrid share)`` variants re-scored.
    suites
        Emission suites the trajectories are scored under (the first is the default one, under
        which the selection is made).
    scoring_mode
        ``lut`` (the study's rounding of speed and acceleration to 0.1, served from cached
        tables; default) or ``exact`` (DESIGN §3 scoring modes).
    safety
        Record SUMO's SSM conflicts (TTC, PET, ...). The SSM device makes a run several times
        slower, so the pipeline records it on a sample of the nominal runs only.
    idm
        Human-driver IDM source (``Scenario.idm_source``); ``None`` keeps the simulator's default.
    secondary_conditions
        Conditions scored under the suites after the first (``None``: all of ``conditions``).
        The other suites are a sensitivity analysis of the headline (all-weather average,
        today's fleet), so they score those conditions and the ``ice`` powertrain only.
    held_group
        A run of the signal-free ceiling (:mod:`ecorust.sumo.ceiling`): the legs of the signal
        group held green for the whole run, the others red; only the vehicles that enter from
        those legs are scored. ``None``: the intersection's own signal program.
    """

    run_id: str
    city: str
    intersection_id: str
    hour: str
    penetration: float
    controller: str
    replicate: int
    seed: int
    inflow_increase_pct: float
    approaches: tuple[tuple[tuple[str, Any], ...], ...]
    intersection_dir: str | None
    warmup_steps: int
    horizon_steps: int
    score: bool
    conditions: tuple[tuple[str, float, float], ...]
    powertrains: tuple[tuple[str, float, float], ...]
    suites: tuple[str, ...] = ("neuralmoves",)
    scoring_mode: str = "lut"
    safety: bool = True
    idm: str | None = None
    secondary_conditions: tuple[tuple[str, float, float], ...] | None = None
    held_group: tuple[str, ...] | None = None

    def key(self) -> str:
        return self.run_id


def task_key(task: SimulationTask) -> str:
    """The executor's item key of a task (its run id)."""
    return task.run_id


@functools.lru_cache(maxsize=8)
def _suite(name: str):
    from ecorust.emissions import load_suite

    return load_suite(name)


_LUT_OWNER: list[tuple[str, str]] = []
"""The intersection whose lookup tables this worker's suites hold."""


def _own_lookup_tables(task: SimulationTask) -> None:
    """Empty the suites' ``lut`` caches when the worker moves on to another intersection.

    The tables of an intersection (its fleet's models × grade bins × climates) are reused by all
    its runs (tasks are chunked by intersection) and rarely by the next intersection's; kept for
    a whole city they grew to 5.4 GB resident in one worker (Salt Lake City, 40 intersections,
    2026-12-16), so a worker keeps one intersection's.
    """
    owner = (task.city, task.intersection_id)
    if _LUT_OWNER and _LUT_OWNER[0] != owner:
        for name in task.suites:
            _suite(name).clear_lut()
    _LUT_OWNER[:] = [owner]


def scenario_of(*, approaches: tuple, intersection_dir: str | None, hour: str, penetration: float, key: str,
                warmup_steps: int, horizon_steps: int, idm: str | None = None, inflow_increase_pct: float = 0.0,
                held_group: tuple[str, ...] | None = None):
    """The :class:`~ecorust.sumo.Scenario` a run simulates (also priced by :mod:`ecorust.assess.cost`)."""
    frame = pl.DataFrame([dict(row) for row in approaches], infer_schema_length=None)
    settings = {
        "hour": conventions.hour_name(hour),
        "penetration": penetration,
        "key": key,
        "warmup_steps": warmup_steps,
        "horizon_steps": horizon_steps,
    }
    if intersection_dir is not None:
        from ecorust.sumo.scenario import load_intersection

        scenario = load_intersection(intersection_dir, frame, **settings)
    else:
        from ecorust.sumo.scenario import scenario_from_approaches

        scenario = scenario_from_approaches(frame, **settings)
    if idm is not None:
        scenario = replace(scenario, idm_source=idm)
    if inflow_increase_pct:
        scenario = replace(scenario.with_inflow_scaled(1 + inflow_increase_pct / 100), key=key)
    if held_group is not None:
        from ecorust.exceptions import ConfigError
        from ecorust.sumo.ceiling import held_green_scenarios

        variants = {tuple(group): variant for group, variant in held_green_scenarios(scenario)}
        if tuple(held_group) not in variants:
            raise ConfigError(f"run `{key}`: no signal group of legs {', '.join(held_group)} "
                              f"(groups: {'; '.join(' '.join(g) for g in variants)})")
        scenario = replace(variants[tuple(held_group)], key=key)
    return scenario


def _scenario_of(task: SimulationTask):
    return scenario_of(
        approaches=task.approaches, intersection_dir=task.intersection_dir, hour=task.hour,
        penetration=0.0 if task.controller == BASELINE else task.penetration, key=task.run_id,
        warmup_steps=task.warmup_steps, horizon_steps=task.horizon_steps, idm=task.idm,
        inflow_increase_pct=task.inflow_increase_pct, held_group=task.held_group,
    )


def held_groups(task: SimulationTask) -> list[tuple[str, ...]]:
    """The signal groups of a task's intersection (:func:`ecorust.sumo.ceiling.held_green_scenarios`):
    one ceiling run per group holds it green."""
    from ecorust.sumo.ceiling import held_green_scenarios

    return [tuple(group) for group, _ in held_green_scenarios(_scenario_of(replace(task, held_group=None)))]


_NETWORKS: dict[str, Path] = {}
"""This worker's built networks, by leg geometry: runs of one intersection (every controller,
seed, adoption level and raised inflow) share one ``netconvert`` call per worker."""


def _network_key(scenario) -> str:
    legs = tuple(replace(leg, inflow_vph_per_lane=0.0) for leg in scenario.legs)
    return hashlib.sha1(repr(legs).encode()).hexdigest()[:16]


def _cached_network(scenario):
    """``scenario`` with ``net_file`` set to this worker's build of its network (built once)."""
    from ecorust.sumo.network import build_network

    if scenario.net_file is not None:
        return scenario
    key = _network_key(scenario)
    path = _NETWORKS.get(key)
    if path is None or not path.exists():
        folder = Path(tempfile.mkdtemp(prefix="ecorust-net-"))
        atexit.register(shutil.rmtree, folder, True)
        path = build_network(scenario.legs, folder).net_file
        _NETWORKS[key] = path
    return replace(scenario, net_file=path)


def _simulate(scenario, controller: str, seed: int, safety: bool):
    """One run of ``scenario`` (as :func:`ecorust.sumo.run` with no scoring), on a cached network."""
    from ecorust.exceptions import EcorustError, SimulationError
    from ecorust.sumo.simulation import Simulation

    scenario = _cached_network(scenario)
    workdir = Path(tempfile.mkdtemp(prefix="ecorust-run-"))
    # The signal program of the plan is written beside the (shared, read-only) network.
    (workdir / "network").mkdir()
    simulation = Simulation(scenario, controller, safety=safety, workdir=workdir)
    try:
        simulation.reset(seed)
        agent = simulation.controller
        if agent.needs_observations:
            while not simulation.done:
                observation = simulation.observations()
                simulation.step(agent.act(observation.values, observation.vehicle_ids) if len(observation) else None)
        else:
            simulation.advance()
        return simulation.finish(score_emissions=False)
    except EcorustError:
        raise
    except Exception as error:  # a SUMO/libsumo failure of another type
        raise SimulationError(f"simulation failed: {error}", scenario_key=scenario.key, sim_time_s=simulation.time_s) from error
    finally:
        simulation.close()
        shutil.rmtree(workdir, ignore_errors=True)


def _metric(metrics: dict[str, Any], name: str) -> float | None:
    """A scalar metric as float; None when absent or not a number (NaN stays NaN)."""
    value = metrics.get(name)
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        return None


def ice_powertrains(powertrains: tuple[tuple[str, float, float], ...]) -> tuple[tuple[str, float, float], ...]:
    """The variants of ``(name, electric share, hybrid share)`` with no electric or hybrid share
    (today's fleet), or the first variant when there is none."""
    return tuple(p for p in powertrains if p[1] <= 0 and p[2] <= 0) or powertrains[:1]


def _powertrain_variant(trajectories: pl.DataFrame, electric_share: float, hybrid_share: float) -> pl.DataFrame:
    """Reassign fuels for a powertrain variant, per vehicle, deterministically (hash of the id)."""
    if electric_share <= 0 and hybrid_share <= 0:
        return trajectories
    draw = (pl.col("vehicle_id").cast(pl.String).hash(seed=17) % 1_000_003).cast(pl.Float64) / 1_000_003
    fuel = (
        pl.when(draw < electric_share)
        .then(pl.lit("electric"))
        .when(draw < electric_share + hybrid_share)
        .then(pl.lit("hybrid"))
        .otherwise(pl.col("fuel").cast(pl.String))
    )
    return trajectories.with_columns(fuel=fuel)


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (netconvert)."""
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


_RUN_METRICS = {
    "throughput_veh": "throughput_veh",
    # Downstream-ghost queue / lane length: mean and maximum over the run (see build_outcomes).
    "queue_ratio_mean": "queue_ratio_mean",
    "queue_ratio_max": "queue_ratio_max",
    "upstream_wait_s": "upstream_wait_s",
    "travel_time_s": "travel_time_s",
    "delay_s": "delay_s",
    "stops": "stops",
    "conflicts": "conflicts",
    "ttc_s": "ttc_min_s",
    "pet_s": "pet_s",
    "max_speed_mps": "max_speed_mps",
    "speed_difference_mps": "speed_difference_mps",
    "deceleration_mps2": "deceleration_rate_mps2",
    "drac_mps2": "drac_max_mps2",
    "vehicles_demanded": "vehicles_demanded",
    "vehicles_never_inserted": "vehicles_never_inserted",
    "vehicles_complete": "completed_vehicles",
    "backlog_flagged": "backlog_flagged",
}
_SAFETY_COLUMNS = ("conflicts", "ttc_s", "pet_s", "max_speed_mps", "speed_difference_mps", "drac_mps2")


def score_run(result, task: SimulationTask, dt: float) -> pl.DataFrame:
    """CO2 of one run under every (suite, powertrain, condition) of ``task`` (the suites after
    the first: the ``ice`` powertrain and ``task.secondary_conditions`` only).

    Returns
    -------
    polars.DataFrame
        ``suite, powertrain, condition, co2_g`` (all vehicle-steps), ``co2_g_per_vehicle`` (the
        one definition, :func:`ecorust.sumo.metrics.co2_per_vehicle`), ``vehicles_complete``,
        ``vehicles_seen``. A ceiling run (``task.held_group``) counts the vehicles of the legs
        held green only.
    """
    from ecorust.sumo.metrics import complete_vehicle_ids, co2_per_vehicle

    trajectories = result.trajectories
    complete = complete_vehicle_ids(result)
    if task.held_group is not None:
        # A ceiling run: the vehicles of the legs held green (the others met a red that never ends).
        entered = result.vehicles.filter(pl.col("origin").is_in(list(task.held_group)))["vehicle_id"].cast(pl.String)
        complete = complete.filter(complete.is_in(entered.implode()))
        trajectories = trajectories.filter(pl.col("vehicle_id").cast(pl.String).is_in(entered.implode()))
    scored = []
    combos = []
    for index, suite_name in enumerate(task.suites):
        suite = _suite(suite_name)
        rows, powertrains = task.conditions, task.powertrains
        if index > 0:
            rows = task.secondary_conditions if task.secondary_conditions is not None else rows
            powertrains = ice_powertrains(powertrains)
        conditions = pl.DataFrame(list(rows), schema=["condition", "temperature_c", "humidity_pct"], orient="row")
        combos += [(suite_name, p, c) for p, _, _ in powertrains for c, _, _ in rows]
        for name, electric_share, hybrid_share in powertrains:
            if trajectories.height == 0:
                per_vehicle = conditions.select("condition").with_columns(
                    vehicle_id=pl.lit(None, pl.String), co2_g=pl.lit(0.0)
                ).head(0)
            else:
                variant = _powertrain_variant(trajectories, electric_share, hybrid_share)
                per_vehicle = suite.score(variant, conditions, mode=task.scoring_mode, by=["vehicle_id"], dt=dt)
            scored.append(
                per_vehicle.select("vehicle_id", "condition", "co2_g").with_columns(
                    suite=pl.lit(suite_name), powertrain=pl.lit(name)
                )
            )
    frame = pl.concat(scored, how="vertical_relaxed")
    table = co2_per_vehicle(frame, complete, by=("suite", "powertrain", "condition"))
    # Groups with no scored vehicle at all (an empty run) still get their row.
    keys = pl.DataFrame(combos, schema=["suite", "powertrain", "condition"], orient="row")
    return keys.join(table, on=["suite", "powertrain", "condition"], how="left").with_columns(
        pl.col("co2_g").fill_null(0.0), pl.col("vehicles_complete").fill_null(0), pl.col("vehicles_seen").fill_null(0)
    )


class _BacklogFilter(logging.Filter):
    """Drops the per-run insertion-backlog warning (the summary counts the flagged runs)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "never inserted" not in str(record.msg)


class _OnceFilter(logging.Filter):
    """Lets each distinct message through once per worker process (a dataset warning about an
    intersection would otherwise repeat for each of its runs)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if message in self.seen:
            return False
        self.seen.add(message)
        return True


def run_simulation_task(task: SimulationTask) -> dict[str, pl.DataFrame]:
    """Simulate one task with SUMO and score its trajectories (executor task function).

    Returns
    -------
    dict
        ``runs``: one row of traffic and safety metrics; ``emissions`` (scored runs only): one
        row per (suite, powertrain, condition), see :func:`score_run`.

    Raises
    ------
    SimulationError
        SUMO failed (the executor records it and carries on).
    """
    # The pipeline reports missing policies once per class and the insertion backlog once per
    # assessment; a worker's per-run warning would repeat them for every task.
    logging.getLogger("ecorust.rl.controller").setLevel(logging.ERROR)
    simulation_log = logging.getLogger("ecorust.sumo.simulation")
    if not any(isinstance(f, _BacklogFilter) for f in simulation_log.filters):
        simulation_log.addFilter(_BacklogFilter())
    scenario_log = logging.getLogger("ecorust.sumo.scenario")
    if not any(isinstance(f, _OnceFilter) for f in scenario_log.filters):
        scenario_log.addFilter(_OnceFilter())
    started = time.perf_counter()
    cpu_started = _cpu_s()
    scenario = _scenario_of(task)
    result = _simulate(scenario, task.controller, task.seed, task.safety)
    simulated = time.perf_counter()
    trajectories = result.trajectories
    metrics = result.metrics
    identity = {
        "run_id": task.run_id,
        "city": task.city,
        "intersection_id": task.intersection_id,
        "hour": task.hour,
        "penetration": task.penetration,
        "controller": task.controller,
        "replicate": task.replicate,
        "seed": task.seed,
        "inflow_increase_pct": task.inflow_increase_pct,
    }
    if task.held_group is not None:
        identity["held_group"] = " ".join(task.held_group)
    run_row: dict[str, Any] = {**identity, **{column: _metric(metrics, name) for column, name in _RUN_METRICS.items()}}
    run_row["vehicles"] = float(trajectories["vehicle_id"].n_unique()) if trajectories.height else 0.0
    run_row["vehicle_steps"] = float(trajectories.height)
    # The cost model's prediction beside the measurement (refits of the cost model need both),
    # from the scenario this run simulated (penetration does not enter the fluid model).
    from ecorust.assess.cost import expected_vehicle_steps

    run_row["vehicle_steps_expected"] = expected_vehicle_steps(scenario)
    run_row["safety_recorded"] = bool(task.safety)
    if not task.safety:
        for name in _SAFETY_COLUMNS:
            run_row[name] = None
    tables = {}
    if task.score:
        _own_lookup_tables(task)
        emissions = score_run(result, task, float(scenario.step_s))
        tables["emissions"] = emissions.with_columns(
            **{name: pl.lit(value) for name, value in identity.items()}
        ).sort("suite", "powertrain", "condition")
    run_row["simulate_s"] = simulated - started
    run_row["score_s"] = time.perf_counter() - simulated
    run_row["wall_s"] = time.perf_counter() - started
    run_row["cpu_s"] = _cpu_s() - cpu_started
    tables["runs"] = pl.DataFrame([run_row])
    return tables
