"""The impact-assessment pipeline behind ``ecorust assess`` (DESIGN §1, issue 7).

:func:`assess_impact` is a sequence of named stages (each reported to the ``progress`` callback):

1. **validate** — every option that can be checked before the first simulation: profile, seeds,
   workers, executor, controllers, emission suites, output folder (:func:`validate_options`).
2. **load** — the dataset (:func:`ecorust.datasets.load_dataset`); missing AADT is imputed on the
   dataset's road graph (:func:`ecorust.flow.impute_flows`) and mapped back to the approaches
   through their ``edge_id`` column (:func:`impute_aadt`).
3. **enumerate** — the scenario tree and its simulation keys (:func:`ecorust.scenarios.enumerate_scenarios`,
   preset ``study``) for the profile's adoption levels and hours.
4. **simulate** — through the executor (:mod:`ecorust.executor`), resumable: the baseline
   (``human``) once per (intersection, hour, seed) — it does not depend on the adoption level —
   and every candidate controller per (simulation key, seed), with common random numbers (the
   same seeds, hence the same arrivals and vehicles, for every controller of an intersection and
   hour). Each run's trajectories are scored in the worker under every emission suite, emission
   condition (season × weather climate) and powertrain variant (:mod:`ecorust.assess.tasks`).
5. **stress** — raised-inflow runs of the candidates (the following-intersection queue for the
   inflow margin r); with the profile's stress gate only for the candidates that passed the
   throughput and waiting-time constraints at nominal demand.
6. **analyse** — outcomes (:mod:`ecorust.assess.outcomes`), the zero-shot selection under the
   default suite, effectiveness with 95 % intervals (:mod:`ecorust.assess.uncertainty`), the
   analyses; tables to ``OUTPUT/tables/*.parquet``, ``OUTPUT/summary.json``,
   ``OUTPUT/intersections.geojson``.
7. **report** — ``OUTPUT/report.html`` (:func:`ecorust.report.write_report`).

The emission measure compared is CO2 per vehicle (g/veh) as defined once in
:func:`ecorust.sumo.metrics.co2_per_vehicle`: per complete traversal of the modeled approaches
inside the measured window, averaged over seeds.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ecorust.assess.analyses import (
    adoption_curve,
    benefit_by_intersection,
    benefit_correlations,
    low_adoption_share,
    pareto_curve,
    policy_choices,
    safety_ratios,
    top_share_overlap,
    top_share_summary,
)
from ecorust.assess.ceiling import ceiling_tables, ceiling_tasks
from ecorust.assess.cost import task_vehicle_steps
from ecorust.assess.constraints import CONSTRAINT_RULES, TAU, InflowMargin, find_inflow_margin, paired_tests
from ecorust.assess.effectiveness import DEFAULT_HOUR_WEIGHTS, annual_effectiveness, annual_weights, regional_effectiveness
from ecorust.assess.outcomes import QUEUE_STATISTICS, Outcomes, build_outcomes, intersection_features
from ecorust.assess.profiles import (
    PROFILES,
    FIXED_CPU_S,
    Profile,
    Run,
    pick_intersections,
    pick_within_budget,
    plan_runs,
    run_cost_s,
    safety_sample,
    stress_runs,
)
from ecorust.assess.selection import Selection, select_policies
from ecorust.assess.tasks import BASELINE, SimulationTask, run_simulation_task, task_key
from ecorust.assess.uncertainty import bootstrap_effectiveness, seed_matrix
from ecorust.exceptions import ConfigError, DataError

__all__ = [
    "PROFILES",
    "Assessment",
    "Profile",
    "SimulationTask",
    "assess_impact",
    "evaluate",
    "run_simulation_task",
    "validate_options",
    "write_tables",
]

log = logging.getLogger(__name__)

Progress = Callable[[str, int, int], None]
"""``progress(stage, done, total)``; ``total`` 0 means indeterminate. Stage ``plan`` carries the
planned simulations and the estimated seconds; a stage ``note:<text>`` is a line for the user."""

OUTPUT_MARKER = ".ecorust-output"
"""File that marks a folder as an ``ecorust assess`` output (only such folders are ever cleared)."""

# Kept for callers of the earlier, private names.
_pick_intersections = pick_intersections


# -- evaluation: outcomes → selection → analyses ----------------------------------------------------


@dataclass
class Assessment:
    """Result of :func:`evaluate` (and of :func:`assess_impact`).

    Attributes
    ----------
    margin
        The inflow margin r and its compliance table.
    selection
        Chosen controller per scenario, and every candidate's decision.
    tables
        The analysis tables by name (written to ``tables/<name>.parquet``).
    summary
        JSON-ready headline numbers and run facts (written to ``summary.json``).
    """

    margin: InflowMargin
    selection: Selection
    tables: dict[str, pl.DataFrame]
    summary: dict[str, Any] = field(default_factory=dict)


def _where(frame: pl.DataFrame, column: str, value: str) -> pl.DataFrame:
    """Rows with ``column == value`` when the table has that column and value, else all rows."""
    if column in frame.columns and (frame[column] == value).any():
        return frame.filter(pl.col(column) == value)
    return frame


def _headline(frame: pl.DataFrame) -> pl.DataFrame:
    """The headline block of a scenario table: today's (ICE) fleet at the all-weather average."""
    return _where(_where(frame, "powertrain", "ice"), "weather", "average")


def _with_interval(table: pl.DataFrame, interval: pl.DataFrame, keys: Sequence[str], suffix: str = "") -> pl.DataFrame:
    if interval.is_empty():
        return table
    keys = [k for k in keys if k in table.columns and k in interval.columns]
    columns = [c for c in interval.columns if c not in keys and c != "effectiveness" and c not in ("intersections", "seeds")]
    renamed = interval.select(*keys, *[pl.col(c).alias(c.replace("effectiveness", f"effectiveness{suffix}")) for c in columns])
    return table.join(renamed, on=keys, how="left")


def evaluate(
    outcomes: Outcomes | pl.DataFrame,
    stress: pl.DataFrame | None = None,
    *,
    baseline: str = BASELINE,
    tau: float = TAU,
    compliance_target: float = 0.99,
    hour_weights=DEFAULT_HOUR_WEIGHTS,
    constraint_rule: str = "paired",
    replicates: int = 2000,
    seed: int = 0,
    unstressed: pl.DataFrame | None = None,
) -> Assessment:
    """From per-(scenario, controller) outcomes to the selection and every analysis table.

    Parameters
    ----------
    outcomes
        :class:`~ecorust.assess.outcomes.Outcomes` of :func:`~ecorust.assess.outcomes.build_outcomes`
        (or, for the seed-mean-only path, its ``outcomes`` table with ``stress`` given: then the
        constraints use the strict seed-mean rule and E has no interval).
    stress
        Only with a bare outcome table.
    baseline, tau, compliance_target, hour_weights
        The study's conventions (DESIGN §4).
    constraint_rule
        ``paired`` (default) or ``strict`` (:mod:`ecorust.assess.constraints`).
    replicates, seed
        Bootstrap draws and generator seed of the 95 % intervals.
    unstressed
        ``run_group, controller`` of candidates deliberately not stress-tested (they emit no less
        than the baseline in any scenario of their key, so the selection cannot choose them):
        their queue constraint is judged on the nominal run, so that their decision says why
        they were not chosen (no reduction) rather than a missing stress run.

    Returns
    -------
    Assessment
    """
    if isinstance(outcomes, Outcomes):
        bundle = outcomes
        table, stress = bundle.outcomes, bundle.stress
    else:
        if stress is None:
            raise ConfigError("evaluate(outcome_table, ...) needs the stress table")
        bundle, table = None, outcomes
    margin = find_inflow_margin(stress, tau=tau, compliance_target=compliance_target)
    at_margin = stress.filter(pl.col("inflow_increase_pct") == margin.increase_pct).select(
        "run_group", "controller", queue_at_margin="downstream_queue_ratio"
    )
    if unstressed is not None and unstressed.height:
        nominal = table.join(unstressed, on=["run_group", "controller"], how="semi").select(
            "run_group", "controller", nominal_queue="downstream_queue_ratio"
        ).unique(["run_group", "controller"])
        at_margin = pl.concat(
            [at_margin, nominal.join(at_margin, on=["run_group", "controller"], how="anti")
             .rename({"nominal_queue": "queue_at_margin"})], how="diagonal_relaxed",
        )
    table = (
        table.rename({"downstream_queue_ratio": "downstream_queue_ratio_nominal"})
        .join(at_margin, on=["run_group", "controller"], how="left")
        .with_columns(
            downstream_queue_ratio=pl.when(pl.col("controller") == baseline)
            .then(pl.col("downstream_queue_ratio_nominal"))
            .otherwise(pl.col("queue_at_margin"))
        )
        .drop("queue_at_margin")
    )
    tests = paired_tests(bundle.seed_metrics, baseline=baseline, rule=constraint_rule) if bundle is not None else None
    selection = select_policies(table, baseline=baseline, tau=tau, tests=tests)
    chosen = selection.chosen
    # The study's blocks: (a) seasons × hours at the all-weather average with today's (ICE) fleet
    # is the headline; (b) adds weather states, (c) powertrain variants. Mixing them would count
    # a season several times, so each analysis reads the block(s) it is about.
    today = _where(chosen, "powertrain", "ice")
    headline = _headline(chosen)
    has_hours = "hour" in headline.columns
    both_hours = has_hours and headline["hour"].n_unique() > 1
    curve = adoption_curve(headline, hour_weights=hour_weights) if has_hours else regional_effectiveness(
        headline, by=["city", "penetration"]
    )
    per_intersection = benefit_by_intersection(headline)
    pareto = pareto_curve(per_intersection)
    season_weather = (
        regional_effectiveness(today, by=["city", "penetration", "season", "weather"])
        if "season" in today.columns
        else pl.DataFrame()
    )
    all_weather = _where(chosen, "weather", "average")
    peak_offpeak = regional_effectiveness(headline, by=["city", "penetration", "hour"]) if has_hours else pl.DataFrame()
    annual = annual_effectiveness(all_weather, hour_weights=hour_weights) if has_hours else pl.DataFrame()
    suite_table = pl.DataFrame()
    rejections = pl.DataFrame()
    if bundle is not None and has_hours:
        default_co2 = bundle.seed_co2.filter(pl.col("suite") == bundle.suites[0])
        matrix = seed_matrix(chosen, default_co2, baseline=baseline)
        weighted = annual_weights(headline, ["city", "penetration"], hour_weights)
        if "aadt_veh" in weighted.columns:
            weighted = weighted.with_columns(_vehicles=pl.col("aadt_veh") * 365.0 * pl.col("_year_share"))
        vehicles = "_vehicles" if "_vehicles" in weighted.columns else None
        annual_ci = bootstrap_effectiveness(weighted, matrix, ["city", "penetration"], weight="_weight",
                                            annual_vehicles=vehicles, replicates=replicates, seed=seed)
        curve = _with_interval(curve, annual_ci, ["city", "penetration"])
        hour_ci = bootstrap_effectiveness(headline, matrix, ["city", "penetration", "hour"], replicates=replicates, seed=seed + 1)
        peak_offpeak = _with_interval(peak_offpeak, hour_ci, ["city", "penetration", "hour"])
        for hour in sorted(hour_ci["hour"].unique().to_list()) if hour_ci.height else []:
            part = hour_ci.filter(pl.col("hour") == hour).drop("hour")
            curve = _with_interval(curve, part, ["city", "penetration"], suffix=f"_{hour}")
        annual_weighted = annual_weights(all_weather, ["city", "penetration", "powertrain"], hour_weights)
        powertrain_ci = bootstrap_effectiveness(
            annual_weighted, seed_matrix(chosen, default_co2, baseline=baseline) if "powertrain" in chosen.columns else matrix,
            ["city", "penetration", "powertrain"], weight="_weight", replicates=replicates, seed=seed + 2,
        )
        annual = _with_interval(annual, powertrain_ci, ["city", "penetration", "powertrain"])
        suite_table = _suite_effectiveness(bundle, chosen, headline, hour_weights, baseline, replicates, seed)
        rejections = _constraint_rejections(selection.decisions)
    tables = {
        "adoption_curve": curve,
        "low_adoption_share": low_adoption_share(curve),
        "effectiveness": regional_effectiveness(chosen),
        "annual_effectiveness": annual,
        "peak_offpeak": peak_offpeak,
        "season_weather": season_weather,
        "suite_effectiveness": suite_table,
        "correlations": benefit_correlations(today),
        "pareto": pareto,
        "top_share": top_share_summary(pareto),
        "venn": top_share_overlap(pareto),
        "spatial": per_intersection,
        "safety": safety_ratios(table, headline, baseline=baseline),
        "policy_choices": policy_choices(chosen, selection.decisions),
        "constraint_rejections": rejections,
        "inflow_margin": margin.compliance,
        "selection": chosen,
        "decisions": selection.decisions,
    }
    if tests is not None:
        tables["constraint_tests"] = tests
    curve_columns = [
        c for c in curve.columns
        if c in ("city", "penetration", "throughput_change", "adopted_share") or c.startswith("effectiveness")
        or c.startswith("co2_saved_t_per_year")
    ]
    summary = {
        "inflow_margin_pct": margin.increase_pct,
        "inflow_margin_met": margin.met,
        "tau": tau,
        "compliance_target": compliance_target,
        "constraint_rule": constraint_rule,
        "annual_average": both_hours,
        "hours": sorted(headline["hour"].unique().to_list()) if has_hours else [],
        "scenarios": chosen.height,
        "intersections": int(chosen["intersection_id"].n_unique()) if "intersection_id" in chosen.columns else 0,
        "adoption_curve": curve.select(curve_columns).to_dicts(),
        "suite_effectiveness": suite_table.to_dicts() if suite_table.height else [],
        "choice_counts": chosen.group_by("chosen_controller").len().sort("chosen_controller").to_dicts(),
        "fallback_reasons": chosen.group_by("fallback_reason").len().sort("fallback_reason", nulls_last=True).to_dicts(),
        "constraint_rejections": rejections.to_dicts() if rejections.height else [],
    }
    return Assessment(margin, selection, tables, summary)


def _suite_effectiveness(bundle: Outcomes, chosen: pl.DataFrame, headline: pl.DataFrame, hour_weights, baseline: str,
                         replicates: int, seed: int) -> pl.DataFrame:
    """Annual E per suite and adoption level, with the controllers chosen under the default suite."""
    rows = []
    weighted = annual_weights(headline, ["city", "penetration"], hour_weights)
    for index, suite in enumerate(bundle.suites):
        co2 = bundle.seed_co2.filter(pl.col("suite") == suite)
        matrix = seed_matrix(chosen, co2, baseline=baseline)
        ci = bootstrap_effectiveness(weighted, matrix, ["city", "penetration"], weight="_weight",
                                     replicates=replicates, seed=seed)
        if ci.height:
            rows.append(ci.with_columns(suite=pl.lit(suite), default=pl.lit(index == 0)))
    if not rows:
        return pl.DataFrame()
    table = pl.concat(rows, how="diagonal_relaxed")
    return table.select("suite", "default", *[c for c in table.columns if c not in ("suite", "default")]).sort(
        "penetration", "suite"
    )


def _constraint_rejections(decisions: pl.DataFrame) -> pl.DataFrame:
    """Per adoption level and candidate: (scenario, candidate) pairs failing each constraint."""
    by = [c for c in ("penetration", "controller") if c in decisions.columns]
    return decisions.group_by(by).agg(
        candidates=pl.len(),
        throughput=(~pl.col("passes_throughput")).sum(),
        wait=(~pl.col("passes_wait")).sum(),
        queue=(~pl.col("passes_queue") & pl.col("passes_throughput") & pl.col("passes_wait")).sum(),
        feasible=pl.col("feasible").sum(),
    ).sort(by)


def write_tables(assessment: Assessment, output: str | os.PathLike[str]) -> None:
    """Write every table of ``assessment`` to ``OUTPUT/tables/<name>.parquet`` and the summary."""
    root = Path(output)
    (root / "tables").mkdir(parents=True, exist_ok=True)
    for name, table in assessment.tables.items():
        temporary = root / "tables" / f".{name}.parquet.tmp"
        table.write_parquet(temporary)
        temporary.replace(root / "tables" / f"{name}.parquet")
    _write_summary(assessment.summary, root)


def _write_summary(summary: dict[str, Any], root: Path) -> None:
    temporary = root / ".summary.json.tmp"
    temporary.write_text(json.dumps(summary, indent=1, default=_json_default))
    temporary.replace(root / "summary.json")


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, Path):
        return str(value)
    return str(value)


def write_geojson(assessment: Assessment, approaches: pl.DataFrame, output: Path, geometry: Mapping[str, Any] | None = None) -> Path:
    """``OUTPUT/intersections.geojson``: a point per intersection with its benefit per adoption level.

    Each feature's properties: ``intersection_id``, ``benefit_<level>`` (fraction, e.g.
    ``benefit_10pct``), ``co2_saved_g_<level>``, ``aadt_veh``, ``ceiling`` (with ``--ceiling``:
    the signal-free ceiling, a fraction, default suite); approach geometry as extra
    ``LineString`` features (``kind: approach``) where the dataset gives it. Opens in QGIS or
    kepler.gl.
    """
    spatial = assessment.tables.get("spatial", pl.DataFrame())
    features = []
    if spatial.height and {"latitude", "longitude"} <= set(spatial.columns):
        levels = sorted(spatial["penetration"].unique().to_list())
        aadt = {}
        if "aadt_per_lane" in approaches.columns:
            aadt = {
                str(k): v for k, v in approaches.filter(pl.col("num_lane") > 0).group_by(
                    pl.col("intersection_id").cast(pl.String)
                ).agg((pl.col("aadt_per_lane") * pl.col("num_lane")).sum()).iter_rows()
            }
        for (intersection,), group in spatial.partition_by("intersection_id", as_dict=True, maintain_order=True).items():
            first = group.row(0, named=True)
            if first["latitude"] is None or first["longitude"] is None:
                continue
            properties: dict[str, Any] = {"intersection_id": str(intersection), "kind": "intersection",
                                          "aadt_veh": aadt.get(str(intersection))}
            if "ceiling" in first:
                properties["ceiling"] = first["ceiling"]
            for row in group.iter_rows(named=True):
                label = f"{100 * row['penetration']:g}pct"
                properties[f"benefit_{label}"] = row["benefit"]
                properties[f"co2_saved_g_{label}"] = row.get("co2_saved_g")
            for level in levels:
                properties.setdefault(f"benefit_{100 * level:g}pct", None)
            features.append({"type": "Feature", "properties": properties,
                             "geometry": {"type": "Point", "coordinates": [float(first["longitude"]), float(first["latitude"])]}})
    for intersection, lines in (geometry or {}).items():
        for approach, coordinates in lines.items():
            features.append({"type": "Feature", "properties": {"intersection_id": str(intersection), "approach": approach,
                                                              "kind": "approach", "geometry_source": "simulated network (schematic)"},
                             "geometry": {"type": "LineString", "coordinates": coordinates}})
    path = output / "intersections.geojson"
    temporary = output / ".intersections.geojson.tmp"
    temporary.write_text(json.dumps({"type": "FeatureCollection", "features": features}, default=_json_default))
    temporary.replace(path)
    return path


# -- the stages ---------------------------------------------------------------------------------------


def _stage(progress: Progress | None, stage: str, done: int = 0, total: int = 0) -> None:
    if progress is not None:
        progress(stage, done, total)


@dataclass(frozen=True, kw_only=True)
class Options:
    """The validated options of one assessment (:func:`validate_options`)."""

    profile: Profile
    suites: tuple[str, ...]
    controllers: tuple[str, ...] | None
    workers: int
    executor: str
    address: str | None
    output: Path
    notes: tuple[str, ...] = ()


def _resolve_profile(profile: str | Profile, seeds: int | None, max_intersections: int | None,
                     ceiling: bool | None = None, adoption: Sequence[float] | None = None) -> Profile:
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise ConfigError(f"unknown profile `{profile}`; allowed: {', '.join(PROFILES)}")
        profile = PROFILES[profile]
    if seeds is not None:
        if seeds < 1:
            raise ConfigError(f"seeds must be ≥ 1, got `{seeds}`")
        profile = replace(profile, seeds=seeds, stress_seeds=min(profile.stress_seeds, seeds))
    if max_intersections is not None:
        if max_intersections < 1:
            raise ConfigError(f"max_intersections must be ≥ 1, got `{max_intersections}`")
        profile = replace(profile, max_intersections=max_intersections, cpu_budget_s=None)
    if ceiling is not None:
        profile = replace(profile, ceiling=bool(ceiling))
    if adoption is not None:
        levels = tuple(sorted({float(level) for level in adoption}))
        if not levels or any(not 0 < level <= 1 for level in levels):
            raise ConfigError(f"--adoption levels must be in (0, 1], got `{', '.join(str(a) for a in adoption) or 'none'}`")
        profile = replace(profile, penetrations=levels)
    if not profile.inflow_increases_pct or profile.inflow_increases_pct[0] != 0:
        raise ConfigError("a profile's inflow increases must start at 0 (the nominal demand)")
    return profile


def validate_options(
    *,
    profile: str | Profile = "quick",
    seeds: int | None = None,
    max_intersections: int | None = None,
    controllers: Sequence[str] | None = None,
    suites: Sequence[str] | str | None = None,
    workers: int | None = None,
    executor: str = "local",
    address: str | None = None,
    output: str | os.PathLike[str] = "ecorust-out",
    overwrite: bool = False,
    resume: bool = False,
    queue_statistic: str = "mean",
    constraint_rule: str = "paired",
    ceiling: bool | None = None,
    adoption: Sequence[float] | None = None,
) -> Options:
    """Check every option that can be checked before the first simulation (a typo costs seconds).

    Raises
    ------
    ConfigError
        Naming the option: unknown profile, seeds/intersections < 1, workers < 1, unknown
        executor, an address without Ray, Ray not installed, an unknown controller spec, an
        emission suite that cannot be loaded (for the profile's own extra suites a note instead),
        an unknown queue statistic or constraint rule, an output folder that cannot be written or
        that holds files ecorust did not write (unless ``overwrite``).
    """
    from ecorust.control import get_controller
    from ecorust.executor import BACKENDS

    notes: list[str] = []
    profile = _resolve_profile(profile, seeds, max_intersections, ceiling, adoption)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be ≥ 1, got `{workers}` (leave it out for one per CPU core)")
    if executor not in BACKENDS:
        raise ConfigError(f"unknown executor `{executor}`; allowed: {', '.join(BACKENDS)}")
    if address is not None and executor != "ray":
        raise ConfigError("--address is only used with --executor ray")
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as error:
            raise ConfigError("--executor ray needs Ray: install the `ray` extra (`pip install 'ecorust[ray]'`)") from error
        if address is not None and ":" not in address and address != "auto":
            raise ConfigError(f"--address must be HOST:PORT (or `auto`), got `{address}`")
    if queue_statistic not in QUEUE_STATISTICS:
        raise ConfigError(f"--queue-statistic must be one of {', '.join(QUEUE_STATISTICS)}, got `{queue_statistic}`")
    if constraint_rule not in CONSTRAINT_RULES:
        raise ConfigError(f"--constraint-test must be one of {', '.join(CONSTRAINT_RULES)}, got `{constraint_rule}`")
    if controllers is not None:
        for spec in controllers:
            if spec == BASELINE:
                continue
            try:
                get_controller(spec)
            except ConfigError as error:
                raise ConfigError(f"--controller `{spec}`: {error}") from error
            except Exception as error:  # a policy file that cannot be read, ...
                raise ConfigError(f"--controller `{spec}` cannot be built: {type(error).__name__}: {error}") from error
    if profile.idm is not None:
        try:
            _idm_source(profile)
        except ConfigError as error:
            raise ConfigError(f"profile `{profile.name}` needs the IntersectionZoo IDM samples: {error}") from error
    asked = [suites] if isinstance(suites, str) else list(suites or [])
    chosen_suites = _check_suites(asked, profile, notes)
    output = Path(output)
    _check_output(output, overwrite=overwrite, resume=resume)
    return Options(
        profile=profile, suites=chosen_suites, controllers=tuple(controllers) if controllers is not None else None,
        workers=workers or os.cpu_count() or 1, executor=executor, address=address, output=output, notes=tuple(notes),
    )


def _check_suites(asked: list[str], profile: Profile, notes: list[str]) -> tuple[str, ...]:
    """The suites to score under (default first): every asked one must load; the profile's extra
    ones are left out, with a note, where they cannot be loaded on this machine."""
    from ecorust.assess.tasks import _suite

    def loads(name: str) -> str | None:
        try:
            _suite(name)
        except Exception as error:  # ConfigError (unknown / missing package), ModelError, ...
            return f"{type(error).__name__}: {error}"
        return None

    if asked:
        seen: list[str] = []
        for name in asked:
            problem = loads(name)
            if problem is not None:
                raise ConfigError(f"--suite `{name}` cannot be loaded: {problem}")
            if name not in seen:
                seen.append(name)
        return tuple(seen)
    kept = []
    for index, name in enumerate(profile.suites):
        problem = loads(name)
        if problem is None:
            kept.append(name)
        elif index == 0:
            raise ConfigError(f"the profile's default suite `{name}` cannot be loaded: {problem}")
        else:
            notes.append(f"Emission suite `{name}` of the profile is not available here and was left out ({problem.splitlines()[0][:200]}).")
    return tuple(kept)


def _check_output(output: Path, *, overwrite: bool, resume: bool) -> None:
    """The output folder exists or can be made, is writable, and holds only what ecorust wrote."""
    if output.exists() and not output.is_dir():
        raise ConfigError(f"--output `{output}` exists and is not a folder")
    if output.is_dir() and any(output.iterdir()) and not (output / OUTPUT_MARKER).exists() and not overwrite:
        raise ConfigError(
            f"--output `{output}` is not empty and was not written by ecorust assess (no `{OUTPUT_MARKER}`); "
            "choose another folder, or pass --overwrite to write into it anyway"
        )
    try:
        output.mkdir(parents=True, exist_ok=True)
        probe = output / ".ecorust-write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as error:
        raise ConfigError(f"--output `{output}` is not writable: {error}") from error
    (output / OUTPUT_MARKER).write_text("written by ecorust assess; ecorust only ever removes what it wrote here\n")
    if not resume:
        for stale in ("summary.json", "report.html", "intersections.geojson"):
            (output / stale).unlink(missing_ok=True)


def impute_aadt(dataset, skip_invalid: bool, notes: list[str]) -> pl.DataFrame:
    """Approaches with every incoming ``aadt_per_lane`` filled (imputed on the road graph).

    Raises
    ------
    DataError
        AADT missing with no road graph to impute it from, or a road graph whose edges do not
        match the approaches' ``edge_id`` (naming the approaches and edges), unless
        ``skip_invalid``.
    """
    import warnings

    from ecorust.exceptions import EcorustWarning

    approaches = dataset.approaches
    missing = approaches.filter((pl.col("num_lane") > 0) & pl.col("aadt_per_lane").is_null())
    if missing.is_empty():
        return approaches
    info = dataset.info
    detail = "the dataset has no road graph to impute them from"
    if info.road_graph is not None and "edge_id" not in approaches.columns:
        detail = (f"the dataset has a road graph (`{Path(info.road_graph).name}`) but the approach table has no "
                  "`edge_id` column linking approaches to its edges")
    elif info.road_graph is not None:
        from ecorust.flow import impute_flows, read_counts, read_network

        # read_network's second value lists the graph's nodes (SUMO junctions), not boundary nodes.
        edges, nodes = read_network(info.road_graph)
        graph_edges = set(edges["edge_id"].cast(pl.String).to_list())
        unmatched = missing.filter(~pl.col("edge_id").cast(pl.String).is_in(list(graph_edges)) | pl.col("edge_id").is_null())
        if unmatched.height and not skip_invalid:
            where = ", ".join(
                f"intersection `{row['intersection_id']}` approach `{row['approach']}` (edge_id `{row['edge_id']}`)"
                for row in unmatched.head(5).to_dicts()
            )
            raise DataError(
                f"dataset `{dataset.name}`: {unmatched.height} approach(es) without AADT name an `edge_id` that the road "
                f"graph `{Path(info.road_graph).name}` does not have: {where}; the graph has {len(graph_edges)} edges "
                f"(e.g. {', '.join(sorted(graph_edges)[:5])}). Fix the edge ids, or pass --skip-invalid"
            )
        counts = read_counts(info.counts) if info.counts is not None else None
        result = impute_flows(edges, counts, nodes=nodes)
        imputed = result.edges.select(
            pl.col("edge_id").cast(pl.String), _imputed_aadt_per_lane=pl.col("aadt_per_lane")
        )
        approaches = (
            approaches.with_columns(pl.col("edge_id").cast(pl.String))
            .join(imputed, on="edge_id", how="left")
            .with_columns(
                imputed_aadt=pl.col("aadt_per_lane").is_null() & (pl.col("num_lane") > 0),
                aadt_per_lane=pl.coalesce("aadt_per_lane", "_imputed_aadt_per_lane"),
            )
            .drop("_imputed_aadt_per_lane")
        )
        notes.append(
            f"AADT imputed by flow decomposition on `{Path(info.road_graph).name}` for "
            f"{missing.height} approaches ({result.summary.get('observed_edges')} observed roads, "
            f"solver {result.summary.get('solver')}, status {result.summary.get('status')})."
        )
        missing = approaches.filter((pl.col("num_lane") > 0) & pl.col("aadt_per_lane").is_null())
        if missing.is_empty():
            return approaches
        detail = "the road graph's imputation left them without a value"
    where = ", ".join(
        f"intersection `{row['intersection_id']}` approach `{row['approach']}`" for row in missing.head(5).to_dicts()
    )
    message = (
        f"dataset `{dataset.name}`: column `aadt_per_lane` is null on {missing.height} incoming approach(es) "
        f"({where}) and {detail}"
    )
    if not skip_invalid:
        raise DataError(message + "; give `road_graph`/`counts` in dataset.toml, or pass --skip-invalid")
    bad = missing["intersection_id"].unique()
    warnings.warn(f"{message}; skipping {bad.len()} intersection(s)", EcorustWarning, stacklevel=3)
    notes.append(f"Skipped {bad.len()} intersection(s) without AADT.")
    return approaches.filter(~pl.col("intersection_id").is_in(bad.implode()))


_impute = impute_aadt


def _seed(base_seed: int, city: str, intersection_id: str, hour: str) -> int:
    """Seed of an (intersection, hour): every controller uses it (common random numbers)."""
    return (zlib.crc32(f"{city}/{intersection_id}/{hour}".encode()) ^ base_seed) & 0x3FFFFFFF


def _default_candidates(notes: list[str], variants: Sequence[str] = ("pi1", "pi2"), plan: bool = True) -> list[str]:
    """The default candidates: the profile's learned policies that drive some partition,
    ``plan`` when it is registered (and the profile has it), and ``glosa``."""
    from ecorust.control import available_controllers

    candidates = [c for c in _learned_candidates(notes) if c.rsplit(":", 1)[-1] in variants]
    if candidates and not plan:
        # policy:auto drives every vehicle through the planner (plan on the partitions without a
        # selected policy, and under every residual policy on plan): it costs a plan run.
        notes.append(f"{', '.join(f'`{c}`' for c in candidates)} not a default candidate of this profile: "
                     "`policy:auto` drives every vehicle through `plan` (its fall-back, and the rule under "
                     "the shipped residual policies), which this profile leaves out for its cost; add it "
                     "with --controller.")
        candidates = []
    if "plan" in available_controllers():
        if plan:
            candidates.append("plan")
        else:
            notes.append("`plan` is not a default candidate of this profile, for its cost (a run at 100 % "
                         "adoption costs 5–6× a human run; see `ecorust.assess.profiles.Profile.plan_candidate`): "
                         "add it with --controller plan.")
    candidates.append("glosa")
    return candidates


def _learned_candidates(notes: list[str]) -> list[str]:
    """The learned-policy candidates ``policy:auto:pi1``/``pi2`` that would drive some partition.

    ``policy:auto`` uses a shipped policy only where ``selection.json`` lists its partition and
    drives every other partition with ``plan``; a variant with no selected partition is therefore
    the ``plan`` controller under another name, and simulating it would double the most expensive
    candidate for identical trajectories. Such a variant is left out with a note.
    """
    try:
        from ecorust.rl.controller import POLICY_DATA, shipped_partitions
    except ImportError as error:
        notes.append(f"Learned policies unavailable ({error}); candidates are the model-based baselines only.")
        return []
    trained = [variant for variant in ("pi1", "pi2") if any(Path(POLICY_DATA).glob(f"*/{variant}/policy.json"))]
    if not trained:
        notes.append(f"No trained policy in `{POLICY_DATA}`; candidates are the model-based baselines only.")
        return []
    selected = shipped_partitions(POLICY_DATA)
    variants = [variant for variant in trained if selected.get(variant)]
    idle = [variant for variant in trained if variant not in variants]
    if idle:
        notes.append(
            f"Shipped policies {', '.join(idle)} are selected for no partition (`{Path(POLICY_DATA) / 'selection.json'}`), "
            "so `policy:auto` would drive every vehicle with `plan`: left out of the default candidates "
            "(name them with --controller to run them anyway)."
        )
    return [f"policy:auto:{variant}" for variant in variants]


def _policy_partitions(controller: str, incoming: pl.DataFrame, penetration: float) -> tuple[set[str], set[str]]:
    """Partitions of a key's approaches for a ``policy:auto`` controller: (with a policy, without)."""
    from ecorust.rl.controller import POLICY_DATA, policy_path
    from ecorust.scenarios import partition_name, partition_of

    parts = controller.split(":")
    variant, _, root = (parts[2] if len(parts) > 2 else "pi1").partition("@")
    partitions = partition_of(
        incoming["num_lane"].to_numpy(), incoming["phase_count"].to_numpy(),
        np.full(incoming.height, penetration), strict=False,
    )
    names = {partition_name(int(p)) for p in set(np.asarray(partitions).tolist()) if p >= 0}
    covered = {name for name in names if (policy_path(name, variant, root or POLICY_DATA) / "policy.json").is_file()}
    return covered, names - covered


def _policy_covers(controller: str, incoming: pl.DataFrame, penetration: float) -> bool:
    """Whether a ``policy:auto`` controller has a trained policy for any approach of a key.

    Elsewhere every vehicle would drive as the baseline, so the run would repeat the baseline.
    """
    if not controller.startswith("policy:auto"):
        return True
    return bool(_policy_partitions(controller, incoming, penetration)[0])


@dataclass(frozen=True, kw_only=True)
class Loaded:
    """The dataset after the load stage."""

    dataset: Any
    approaches: pl.DataFrame
    city: str
    ids: list[str]
    incoming: dict[str, pl.DataFrame]


def load_stage(dataset, skip_invalid: bool, notes: list[str]) -> Loaded:
    """Load the dataset and impute its missing AADT."""
    from ecorust.datasets import load_dataset

    loaded = load_dataset(dataset, skip_invalid=skip_invalid)
    approaches = impute_aadt(loaded, skip_invalid, notes).with_columns(pl.col("intersection_id").cast(pl.String))
    ids = sorted(approaches.filter(pl.col("num_lane") > 0)["intersection_id"].unique().to_list())
    if not ids:
        raise DataError(f"dataset `{loaded.name}` has no intersection with an incoming approach to simulate")
    city = str(approaches["city"][0]) if "city" in approaches.columns else loaded.name
    incoming = {
        str(key): group
        for (key,), group in approaches.filter(pl.col("num_lane") > 0).partition_by("intersection_id", as_dict=True).items()
    }
    return Loaded(dataset=loaded, approaches=approaches, city=city, ids=ids, incoming=incoming)


def _missing_policy_lines(candidates: Sequence[str], loaded: Loaded, profile: Profile, ids: Sequence[str]) -> list[str]:
    """One line per lane/phase class with no trained policy (not one per run, level or variant)."""
    import re

    missing: dict[str, dict[str, set]] = {}
    for controller in candidates:
        if not controller.startswith("policy:auto"):
            continue
        variant = controller.split(":")[2] if controller.count(":") >= 2 else "pi1"
        for intersection in ids:
            for penetration in profile.penetrations:
                for name in _policy_partitions(controller, loaded.incoming[intersection], penetration)[1]:
                    match = re.match(r"adoption(\d+)-(.*)", name)
                    level, klass = (match.group(1), match.group(2)) if match else ("?", name)
                    entry = missing.setdefault(klass, {"variants": set(), "levels": set(), "where": set()})
                    entry["variants"].add(variant)
                    entry["levels"].add(int(level) if level.isdigit() else level)
                    entry["where"].add(intersection)
    lines = []
    for klass, entry in sorted(missing.items()):
        levels = sorted(entry["levels"], key=str)
        every = set(levels) == {round(100 * p) for p in profile.penetrations}
        lines.append(
            f"No trained policy ({'/'.join(sorted(entry['variants']))}) for lane/phase class `{klass}` at "
            f"{'any adoption level' if every else 'adoption ' + ', '.join(f'{v}%' for v in levels)}: its vehicles "
            f"drive as humans at {len(entry['where'])} intersection(s)."
        )
    return lines


def _choose_intersections(loaded: Loaded, profile: Profile, candidates: Sequence[str], notes: list[str]) -> list[str]:
    def covers(intersection):
        return lambda controller, penetration: _policy_covers(controller, loaded.incoming[intersection], penetration)

    costs = {
        i: sum(run_cost_s(profile, run) for run in plan_runs(profile, candidates, covers(i)))
        for i in loaded.ids
    }
    chosen = pick_within_budget(loaded.ids, profile, costs)
    if profile.cpu_budget_s is not None and len(chosen) < min(len(loaded.ids), profile.max_intersections or len(loaded.ids)):
        notes.append(
            f"{len(chosen)} intersection(s) fit the profile's budget of {profile.cpu_budget_s:.0f} CPU-seconds "
            f"(estimated cost of the runs per intersection with candidates {', '.join(candidates)})."
        )
    return chosen


@dataclass(frozen=True, kw_only=True)
class Enumerated:
    """The scenario stage's result."""

    scenario_set: Any
    scenarios: pl.DataFrame
    conditions: tuple[tuple[str, float, float], ...]
    powertrains: tuple[tuple[str, float, float], ...]
    headline_conditions: tuple[tuple[str, float, float], ...] | None = None
    """The conditions of the headline block (all-weather average), scored under the other suites."""


def enumerate_stage(approaches: pl.DataFrame, profile: Profile, climate, city: str, seed: int) -> Enumerated:
    """The scenario table of the chosen intersections and its emission conditions."""
    from ecorust.scenarios import POWERTRAIN_MIX, enumerate_scenarios

    scenario_set = enumerate_scenarios(
        approaches,
        preset="study",
        levels={"penetration": list(profile.penetrations), "hour": list(profile.hours)},
        climate=climate,
        seed=seed,
    )
    scenarios = scenario_set.scenarios
    if "city" not in scenarios.columns:
        scenarios = scenarios.with_columns(city=pl.lit(city))
    scenarios = scenarios.with_columns(
        pl.col("intersection_id").cast(pl.String),
        *[pl.col(c).cast(pl.String) for c in ("hour", "season", "weather", "powertrain", "block")
          if c in scenarios.columns],
    )
    climates = scenarios.select("temperature_c", "humidity_pct").unique().sort("temperature_c", "humidity_pct")
    climates = climates.with_columns(condition=pl.format("c{}", pl.int_range(pl.len())))
    scenarios = scenarios.join(climates, on=["temperature_c", "humidity_pct"], how="left")
    conditions = tuple(climates.select("condition", "temperature_c", "humidity_pct").iter_rows())
    powertrain_names = sorted(scenarios["powertrain"].unique().to_list())
    powertrains = tuple((name, *POWERTRAIN_MIX[name]) for name in powertrain_names)
    # The other suites are compared on the headline block only (all-weather average, today's fleet).
    headline = _headline(scenarios)
    used = set(headline["condition"].unique().to_list())
    headline_conditions = tuple(c for c in conditions if c[0] in used)
    return Enumerated(scenario_set=scenario_set, scenarios=scenarios, conditions=conditions, powertrains=powertrains,
                      headline_conditions=headline_conditions)


def _idm_source(profile: Profile) -> str | None:
    if profile.idm != "intersectionzoo":
        return profile.idm
    from ecorust.emissions.presets import intersectionzoo_folder

    return f"intersectionzoo:{intersectionzoo_folder() / 'resources' / 'idm_params'}"


def make_tasks(
    runs_of: Mapping[str, Sequence[Run]], loaded: Loaded, approaches: pl.DataFrame, profile: Profile,
    enumerated: Enumerated, suites: Sequence[str], seed: int,
) -> list[SimulationTask]:
    """The executor items of the planned runs (grouped by intersection: a worker reuses its network)."""
    rows_of = {
        str(key): tuple(tuple(sorted(row.items())) for row in group.drop("city", strict=False).to_dicts())
        for (key,), group in approaches.partition_by("intersection_id", as_dict=True, maintain_order=True).items()
    }
    data = loaded.dataset
    idm = _idm_source(profile)
    tasks = []
    for intersection, runs in runs_of.items():
        # The published network where the dataset ships one (an IntersectionZoo city folder, or the
        # embedded Salt Lake City), as `ecorust simulate --network auto` does; else ecorust builds it.
        folder = data.intersection_dir(intersection)
        for run in runs:
            tasks.append(
                SimulationTask(
                    run_id=run.run_id(intersection), city=loaded.city, intersection_id=intersection, hour=run.hour,
                    penetration=run.penetration, controller=run.controller, replicate=run.replicate,
                    seed=_seed(seed, loaded.city, intersection, run.hour) + run.replicate,
                    inflow_increase_pct=run.inflow_increase_pct, approaches=rows_of[intersection],
                    intersection_dir=str(folder) if folder is not None else None,
                    warmup_steps=profile.warmup_steps, horizon_steps=profile.horizon_steps, score=run.score,
                    conditions=enumerated.conditions, powertrains=enumerated.powertrains, suites=tuple(suites),
                    secondary_conditions=enumerated.headline_conditions,
                    scoring_mode=profile.scoring_mode, safety=run.safety, idm=idm,
                )
            )
    return tasks


def _task_cost_s(profile: Profile, task: SimulationTask) -> float:
    """The cost model's CPU seconds of ``task``, priced by its expected traffic (:mod:`ecorust.assess.cost`)."""
    return run_cost_s(profile, Run(hour=task.hour, controller=task.controller, penetration=task.penetration,
                                   inflow_increase_pct=task.inflow_increase_pct, replicate=task.replicate,
                                   score=task.score, safety=task.safety), task_vehicle_steps(task))


def simulate_stage(tasks: Sequence[SimulationTask], folder: Path, options: Options, resume: bool,
                   progress: Progress | None, stage: str, offset: int = 0, total: int | None = None,
                   remaining_cpu_s: float | None = None):
    """Run ``tasks`` through the executor into ``folder`` (resumable); the runs, emissions and failures.

    With ``remaining_cpu_s`` (the cost model's CPU seconds of all the runs still to come), once a
    tenth of ``tasks`` has finished the measured CPU seconds of those runs against the cost model
    give a revised estimate, reported as a ``note:`` stage.
    """
    from ecorust.executor import make_chunks, read_failures, read_table, run_chunks

    # Small chunks (a killed run loses little, the progress bar moves often) whose size does not
    # depend on the worker count, so a resume with other --workers finds the same chunks; the
    # tasks come grouped by intersection, so a chunk's runs share the worker's network.
    chunks = make_chunks(list(tasks), 8, key=task_key)
    # The simulations themselves identify the work: a resume is valid exactly when it would run
    # the same tasks (analysis-only settings such as τ may change between runs).
    fingerprint = hashlib.sha1("\n".join(repr(task) for task in tasks).encode()).hexdigest()[:16]
    total = total if total is not None else len(tasks)
    done = offset
    measured = {"cpu": 0.0, "model": 0.0, "runs": 0, "revised": False}

    def on_chunk(chunk, report) -> None:
        nonlocal done
        done += len(chunk.items)
        _stage(progress, stage, done, total)
        if remaining_cpu_s is None or measured["revised"]:
            return
        shard = folder / "shards" / "runs" / f"{chunk.chunk_id}.parquet"
        try:
            cpu = float(pl.read_parquet(shard, columns=["cpu_s"])["cpu_s"].sum())
        except (OSError, pl.exceptions.PolarsError):
            return
        measured["cpu"] += cpu
        measured["model"] += sum(_task_cost_s(options.profile, task) for task in chunk.items)
        measured["runs"] += len(chunk.items)
        if measured["runs"] >= max(16, len(tasks) // 10) and measured["model"] > 0:
            measured["revised"] = True
            ratio = measured["cpu"] / measured["model"]
            left_s = max(0.0, remaining_cpu_s - measured["model"]) * ratio / options.workers
            _stage(progress, f"note:after {measured['runs']} runs their CPU time is {ratio:.2f}× the cost model: "
                             f"about {left_s / 60:.1f} min of simulation left on {options.workers} worker(s)", 0, 0)

    report = None
    if tasks:
        if options.executor == "local":
            # Two worker processes on two cores: one thread each for Polars and the scorer's rayon
            # pool (the workers inherit this environment; the driver's pools are already made).
            os.environ.setdefault("POLARS_MAX_THREADS", "1")
            os.environ.setdefault("RAYON_NUM_THREADS", "1")
        report = run_chunks(
            run_simulation_task, chunks, folder, executor=options.executor, workers=options.workers,
            address=options.address, resume=resume, fingerprint=fingerprint, on_chunk_done=on_chunk,
        )
    runs = read_table(folder, "runs") if tasks else pl.DataFrame()
    emissions = read_table(folder, "emissions") if tasks else pl.DataFrame()
    failures = read_failures(folder) if tasks else pl.DataFrame()
    return runs, emissions, failures, report


def _gated_stress(runs: pl.DataFrame, profile: Profile, intersections: Sequence[str], rule: str,
                  emissions: pl.DataFrame | None = None, suite: str | None = None) -> dict[str, list[Run]]:
    """Stress runs of the candidate keys that pass the throughput and waiting-time tests and,
    with ``emissions``, emit less than the baseline (seed mean, suite ``suite``) under at least
    one scored (powertrain, condition): the selection never chooses any other candidate, so
    its queue at raised inflow decides nothing."""
    if runs.is_empty():
        return {}
    nominal = runs.filter(pl.col("inflow_increase_pct") == 0).with_columns(pl.col("penetration").round(6))
    levels = nominal.filter(pl.col("controller") != BASELINE).select("intersection_id", "hour", "penetration").unique()
    values = nominal.select("intersection_id", "hour", "penetration", "controller", "replicate",
                            pl.col("throughput_veh").cast(pl.Float64), pl.col("upstream_wait_s").cast(pl.Float64))
    is_base = pl.col("controller") == BASELINE
    seeds = pl.concat(
        [levels.join(values.filter(is_base).drop("penetration"), on=["intersection_id", "hour"]),
         levels.join(values.filter(~is_base), on=["intersection_id", "hour", "penetration"])],
        how="diagonal_relaxed",
    ).with_columns(run_group=pl.format("{}|{}|{}", "intersection_id", "hour", "penetration"))
    tests = paired_tests(seeds, rule=rule)
    passing = tests.filter(pl.col("passes_throughput") & pl.col("passes_wait"))
    if emissions is not None and not emissions.is_empty():
        cleaner = _cleaner_keys(emissions, suite).select(
            pl.format("{}|{}|{}", "intersection_id", "hour", "penetration").alias("run_group"), "controller"
        )
        passing = passing.join(cleaner, on=["run_group", "controller"], how="semi")
    planned: dict[str, list[Run]] = {}
    for run_group, controller in passing.select("run_group", "controller").iter_rows():
        intersection, hour, penetration = run_group.split("|")
        planned.setdefault(intersection, []).extend(stress_runs(profile, hour, controller, float(penetration)))
    return {i: sorted(planned[i], key=lambda r: (r.hour, r.penetration, r.controller, r.inflow_increase_pct, r.replicate))
            for i in intersections if i in planned}


def _cleaner_keys(emissions: pl.DataFrame, suite: str | None) -> pl.DataFrame:
    """``intersection_id, hour, penetration, controller`` of the candidates whose seed-mean CO2
    per vehicle is below the baseline's in at least one (powertrain, condition) of the key
    (nominal runs; penetration rounded to 6 decimals)."""
    scored = emissions.filter(pl.col("inflow_increase_pct") == 0).with_columns(pl.col("penetration").round(6))
    if suite is not None and "suite" in scored.columns:
        scored = scored.filter(pl.col("suite") == suite)
    means = scored.group_by("intersection_id", "hour", "penetration", "controller", "powertrain", "condition").agg(
        co2=pl.col("co2_g_per_vehicle").mean()
    )
    base = means.filter(pl.col("controller") == BASELINE).select(
        "intersection_id", "hour", "powertrain", "condition", base_co2="co2"
    )
    return (
        means.filter(pl.col("controller") != BASELINE)
        .join(base, on=["intersection_id", "hour", "powertrain", "condition"], how="inner")
        .filter(pl.col("co2") < pl.col("base_co2"))
        .select("intersection_id", "hour", "penetration", "controller")
        .unique()
    )


def _unstressed(emissions: pl.DataFrame, suite: str) -> pl.DataFrame:
    """Outcome ``run_group, controller`` of the candidates left out of the stress runs because
    they emit no less than the baseline anywhere in their key (see :func:`_gated_stress`)."""
    scored = emissions.filter((pl.col("inflow_increase_pct") == 0) & (pl.col("controller") != BASELINE))
    keys = scored.select("intersection_id", "hour", pl.col("penetration").round(6), "controller").unique()
    return keys.join(_cleaner_keys(emissions, suite), on=["intersection_id", "hour", "penetration", "controller"],
                     how="anti").select(
        pl.format("{}/{}/p{}", "intersection_id", "hour", "penetration").alias("run_group"), "controller"
    )


CHECK_VEHICLE = (21, "gas", 2015)
"""The vehicle whose anchor-point rates the report shows per suite (a 2015 gasoline passenger car)."""


def suite_checks(suites: Sequence[str]) -> pl.DataFrame:
    """Per suite: the ``ecorust emissions check`` rates of :data:`CHECK_VEHICLE` at the anchor points,
    and the number of implausible rates flagged over all of the suite's models (empty when the
    check is not available)."""
    try:
        from ecorust.emissions.check import check_suite
    except ImportError:
        return pl.DataFrame()
    from ecorust.assess.tasks import _suite

    frames = []
    for name in suites:
        try:
            suite = _suite(name)
            whole = check_suite(suite)
            vehicle = check_suite(suite, [CHECK_VEHICLE]) if CHECK_VEHICLE in {m.key for m in suite.spec.models} else whole
        except Exception as error:  # a check that cannot run must not lose the assessment
            log.warning("emissions check of `%s` failed: %s", name, error)
            continue
        first = vehicle.table.filter(
            (pl.col("vehicle_class") == vehicle.table["vehicle_class"][0]) & (pl.col("model_year") == vehicle.table["model_year"][0])
            & (pl.col("fuel") == vehicle.table["fuel"][0])
        )
        frames.append(first.select(
            pl.lit(name).alias("suite"), "anchor", "rate_g_per_s", "rate_g_per_km", "flags",
        ).with_columns(flagged_rates=pl.lit(whole.flags.height), passed=pl.lit(whole.passed)))
    return pl.concat(frames, how="diagonal_relaxed") if frames else pl.DataFrame()


def _version() -> str:
    from ecorust import __version__

    return __version__


def provenance(options: Options, candidates: Sequence[str], seed: int) -> dict[str, Any]:
    """Where a result comes from: versions, commit, SUMO, suites, policies (ids and hashes), seeds, command."""
    import subprocess

    info: dict[str, Any] = {"ecorust_version": _version(), "command_line": " ".join(sys.argv)}
    try:
        info["git_commit"] = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=5,
        ).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        info["git_commit"] = None
    try:
        import sumo

        completed = subprocess.run([str(Path(sumo.SUMO_HOME) / "bin" / "sumo"), "--version"], capture_output=True,
                                   text=True, timeout=30)
        info["sumo_version"] = (completed.stdout.splitlines() or [None])[0]
    except (ImportError, OSError, subprocess.SubprocessError):
        info["sumo_version"] = None
    suites = []
    from ecorust.assess.tasks import _suite

    for name in options.suites:
        suite = _suite(name)
        spec = getattr(suite, "spec", None)
        provenance_of = dict(getattr(spec, "provenance", {}) or {})
        digest = hashlib.sha256(repr([(m.key, m.idle_floor_g_per_s) for m in spec.models]).encode()).hexdigest()[:16] if spec else None
        suites.append({"name": name, "suite": getattr(spec, "name", name), "models": len(suite),
                       "version": provenance_of.get("version"), "models_sha256": digest,
                       "provenance": {k: str(v)[:200] for k, v in provenance_of.items()}})
    info["suites"] = suites
    policies = []
    if any(c.startswith("policy:auto") for c in candidates):
        try:
            from ecorust.rl.controller import POLICY_DATA

            for path in sorted(Path(POLICY_DATA).glob("*/*/policy.json")):
                digest = hashlib.sha256()
                for part in sorted(path.parent.iterdir()):
                    if part.is_file():
                        digest.update(part.name.encode())
                        digest.update(part.read_bytes())
                policies.append({"id": f"{path.parent.parent.name}/{path.parent.name}", "sha256": digest.hexdigest()[:16]})
        except ImportError:
            pass
    info["policies"] = policies
    info["base_seed"] = seed
    return info


EARTH_RADIUS_M = 6_371_008.8
"""Mean Earth radius (IUGG), for placing network metres around an intersection's coordinates."""


def _approach_geometry(loaded: Loaded, ids: Sequence[str]) -> dict[str, dict[str, list]]:
    """Approach polylines (lon, lat) of the intersections whose SUMO network the dataset ships.

    IntersectionZoo's networks are in local metres without a geographic projection
    (``projParameter="!"``) and schematic: one straight leg per approach of the approach table,
    with its length, on the network's axes. Each approach edge ``<leg>2TL``'s first lane is
    placed around the intersection's published latitude/longitude (the junction ``TL`` at that
    point, x east and y north, equirectangular offsets) — a picture of the simulated legs, not a
    survey of the streets. Synthetic datasets (no network) give no geometry.
    """
    import math
    import xml.etree.ElementTree as ElementTree

    data = loaded.dataset
    if not {"latitude", "longitude"} <= set(loaded.approaches.columns):
        return {}
    where = {
        str(i): (lat, lon)
        for i, lat, lon in loaded.approaches.select(
            pl.col("intersection_id").cast(pl.String), "latitude", "longitude"
        ).unique("intersection_id").iter_rows()
        if lat is not None and lon is not None
    }
    out: dict[str, dict[str, list]] = {}
    for intersection in ids:
        folder = data.intersection_dir(intersection)
        if folder is None or str(intersection) not in where:
            continue
        lat0, lon0 = where[str(intersection)]
        centre, shapes, edge = None, {}, None
        try:
            for event, element in ElementTree.iterparse(folder / "net.net.xml", events=("start", "end")):
                if event == "start" and element.tag == "edge":
                    edge = element.get("id", "")
                elif event == "start" and element.tag == "lane" and edge and edge.endswith("2TL") and edge not in shapes:
                    shapes[edge] = [tuple(float(v) for v in point.split(",")[:2]) for point in element.get("shape", "").split()]
                elif event == "end" and element.tag == "junction" and element.get("id") == "TL":
                    centre = (float(element.get("x", "nan")), float(element.get("y", "nan")))
                if event == "end" and element.tag in ("edge", "junction"):
                    edge = None if element.tag == "edge" else edge
                    element.clear()
        except (OSError, ElementTree.ParseError, ValueError) as error:
            log.warning("no approach geometry for intersection %s (%s: %s)", intersection, folder / "net.net.xml", error)
            continue
        if centre is None or not shapes:
            continue
        scale_lat = 180 / (math.pi * EARTH_RADIUS_M)
        scale_lon = scale_lat / math.cos(math.radians(lat0))
        out[str(intersection)] = {
            edge[: -len("2TL")]: [[lon0 + (x - centre[0]) * scale_lon, lat0 + (y - centre[1]) * scale_lat] for x, y in points]
            for edge, points in sorted(shapes.items()) if len(points) >= 2
        }
    return out


def assess_impact(
    dataset: str | os.PathLike[str] = "salt-lake-city",
    *,
    output: str | os.PathLike[str] = "ecorust-out",
    profile: str | Profile = "quick",
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    skip_invalid: bool = False,
    controllers: Sequence[str] | None = None,
    suite: str | Sequence[str] | None = None,
    seed: int = 0,
    seeds: int | None = None,
    max_intersections: int | None = None,
    report: bool = True,
    queue_statistic: str = "mean",
    constraint_rule: str = "paired",
    ceiling: bool | None = None,
    adoption: Sequence[float] | None = None,
    progress: Progress | None = None,
) -> Assessment:
    """Run the impact assessment of a dataset end to end (``ecorust assess``).

    Parameters
    ----------
    dataset
        Embedded dataset name, IntersectionZoo city folder or approach table (DESIGN §3).
    output
        Output folder: ``shards/`` (executor), ``tables/``, ``summary.json``, ``report.html``,
        ``intersections.geojson``. A non-empty folder that ecorust did not write is refused
        unless ``overwrite``.
    profile
        ``smoke``, ``quick`` (default), ``full`` or ``study-faithful``, or a :class:`Profile`.
    executor, workers, address
        Back-end of :func:`ecorust.executor.run_chunks` (``local`` or ``ray``).
    resume
        Keep the finished simulations of an earlier (killed) run into ``output``.
    overwrite
        Write into a non-empty folder that has no ecorust output marker.
    skip_invalid
        Skip invalid dataset rows (with a warning) instead of raising :class:`DataError`.
    controllers
        Candidate controllers (default: the learned policies π¹, π² where available, ``plan``
        where registered, and ``glosa``).
    suite
        Emission suite(s) (:func:`ecorust.emissions.load_suite`), the first the default under
        which the selection is made; default: the profile's suites.
    seed
        Base seed of the simulations (and of the bootstrap).
    seeds, max_intersections
        Override the profile's seed count and intersection count (an explicit intersection count
        also lifts the profile's CPU budget).
    report
        Write ``report.html`` at the end (without it, a stale report of an earlier run is removed).
    queue_statistic
        Downstream queue ratio of the following-intersection constraint: ``mean`` or ``max``
        (:func:`~ecorust.assess.outcomes.build_outcomes`).
    constraint_rule
        ``paired`` (default) or ``strict`` (:mod:`ecorust.assess.constraints`).
    ceiling
        Run the signal-free ceiling (:mod:`ecorust.assess.ceiling`: tables ``ceiling`` and
        ``ceiling_by_intersection``, a ``ceiling`` column in ``spatial``); default: the profile's.
    adoption
        Adoption levels (fractions in (0, 1]) instead of the profile's (e.g. ``[1.0]`` to run
        ``--profile full`` at one level).
    progress
        Stage progress callback (the CLI draws rich progress bars from it).

    Returns
    -------
    Assessment

    Raises
    ------
    ConfigError
        Bad options (all checked before the first simulation).
    DataError
        Invalid dataset (unless ``skip_invalid``), or no simulation succeeded.
    """
    started = time.perf_counter()
    timings: dict[str, float] = {}

    def timed(name: str, since: float) -> None:
        timings[name] = time.perf_counter() - since

    # 1. validate
    stage_started = time.perf_counter()
    options = validate_options(
        profile=profile, seeds=seeds, max_intersections=max_intersections, controllers=controllers, suites=suite,
        workers=workers, executor=executor, address=address, output=output, overwrite=overwrite, resume=resume,
        queue_statistic=queue_statistic, constraint_rule=constraint_rule, ceiling=ceiling, adoption=adoption,
    )
    profile, output = options.profile, options.output
    notes = list(options.notes)
    timed("validate", stage_started)

    # 2. load and impute
    _stage(progress, "load", 0, 1)
    stage_started = time.perf_counter()
    loaded = load_stage(dataset, skip_invalid, notes)
    candidates = list(options.controllers) if options.controllers is not None else _default_candidates(notes, profile.learned_variants, profile.plan_candidate)
    candidates = [c for c in candidates if c != BASELINE]
    if not candidates:
        raise ConfigError("no candidate controller to assess against the baseline")
    chosen_ids = _choose_intersections(loaded, profile, candidates, notes)
    approaches = loaded.approaches.filter(pl.col("intersection_id").is_in(chosen_ids))
    missing_policies = _missing_policy_lines(candidates, loaded, profile, chosen_ids)
    timed("load", stage_started)
    _stage(progress, "load", 1, 1)

    # 3. scenarios and simulation keys
    _stage(progress, "enumerate", 0, 1)
    stage_started = time.perf_counter()
    enumerated = enumerate_stage(approaches, profile, loaded.dataset.climate, loaded.city, seed)
    timed("enumerate", stage_started)
    _stage(progress, "enumerate", 1, 1)

    # 4. nominal simulations
    safety_ids = safety_sample(chosen_ids, profile.safety_share)

    def covers(intersection):
        return lambda controller, penetration: _policy_covers(controller, loaded.incoming[intersection], penetration)

    nominal_runs = {
        i: plan_runs(profile, candidates, covers(i), safety=i in safety_ids, stress=not profile.stress_gate)
        for i in chosen_ids
    }
    tasks = make_tasks(nominal_runs, loaded, approaches, profile, enumerated, options.suites, seed)
    uncovered = sum(
        1 for i in chosen_ids for p in profile.penetrations for c in candidates if not _policy_covers(c, loaded.incoming[i], p)
    ) * len(profile.hours)
    if uncovered:
        notes.append(
            f"{uncovered} (intersection, hour, adoption level, learned policy) combinations have no trained "
            "policy for any approach (they would repeat the baseline) and were not simulated."
        )
    gated_stress: list[SimulationTask] = []
    if profile.stress_gate:
        # The estimate assumes every candidate key passes (the upper bound of the stress stage).
        gated = {
            i: [s for r in runs if r.controller != BASELINE and r.replicate == 0
                for s in stress_runs(profile, r.hour, r.controller, r.penetration)]
            for i, runs in nominal_runs.items()
        }
        gated_stress = make_tasks(gated, loaded, approaches, profile, enumerated, options.suites, seed)
    expected_stress = len(gated_stress)
    held_tasks = ceiling_tasks(tasks, enumerated.headline_conditions) if profile.ceiling else []
    estimate_s = (
        sum(_task_cost_s(profile, t) for t in [*tasks, *gated_stress, *held_tasks])
    ) / options.workers + FIXED_CPU_S / min(options.workers, 2)
    total_runs = len(tasks) + expected_stress + len(held_tasks)
    log.info("%d simulations on %d worker(s); estimated %.0f s", total_runs, options.workers, estimate_s)
    _stage(progress, "plan", total_runs, round(estimate_s))
    for line in missing_policies:
        _stage(progress, "note:" + line, 0, 0)
    _stage(progress, "simulate", 0, total_runs)
    stage_started = time.perf_counter()
    runs, emissions, failures, report_nominal = simulate_stage(
        tasks, output, options, resume, progress, "simulate", total=total_runs,
        remaining_cpu_s=(estimate_s - FIXED_CPU_S / min(options.workers, 2)) * options.workers,
    )
    timed("simulate", stage_started)
    if runs.is_empty() or emissions.is_empty():
        detail = failures["message"][0].splitlines()[0] if failures.height else "no result"
        raise DataError(f"no simulation succeeded ({failures.height} failed; first: {detail})")

    # 5. stress runs (gated: only candidates that passed the cheaper constraints)
    stress_count = 0
    report_stress = None
    if profile.stress_gate and len(profile.inflow_increases_pct) > 1:
        stage_started = time.perf_counter()
        planned = _gated_stress(runs, profile, chosen_ids, constraint_rule, emissions, options.suites[0])
        stress_tasks = make_tasks(planned, loaded, approaches, profile, enumerated, options.suites, seed)
        stress_count = len(stress_tasks)
        stress_runs_table, _, stress_failures, report_stress = simulate_stage(
            stress_tasks, output / "stress", options, resume, progress, "simulate", offset=len(tasks),
            total=len(tasks) + stress_count,
        )
        if stress_runs_table.height:
            runs = pl.concat([runs, stress_runs_table], how="diagonal_relaxed")
        if stress_failures.height:
            failures = pl.concat([failures, stress_failures], how="diagonal_relaxed")
        timed("stress", stage_started)

    # 5b. the signal-free ceiling (human drivers, each signal group held green in turn)
    held_emissions, report_ceiling = pl.DataFrame(), None
    if held_tasks:
        stage_started = time.perf_counter()
        _, held_emissions, held_failures, report_ceiling = simulate_stage(
            held_tasks, output / "ceiling", options, resume, progress, "simulate", offset=len(tasks) + stress_count,
            total=len(tasks) + stress_count + len(held_tasks),
        )
        if held_failures.height:
            failures = pl.concat([failures, held_failures], how="diagonal_relaxed")
        timed("ceiling", stage_started)
    simulated = len(tasks) + stress_count + len(held_tasks)
    _stage(progress, "simulate", simulated, simulated)

    # 6. outcomes, selection and analyses
    _stage(progress, "analyse", 0, 1)
    stage_started = time.perf_counter()
    outcomes = build_outcomes(
        runs, emissions, enumerated.scenarios, intersection_features(approaches), queue_statistic=queue_statistic,
        suites=options.suites,
    )
    unstressed = _unstressed(emissions, options.suites[0]) if profile.stress_gate else None
    assessment = evaluate(outcomes, compliance_target=profile.compliance_target, constraint_rule=constraint_rule, seed=seed,
                          unstressed=unstressed)
    assessment.tables["failures"] = failures.select(
        "chunk_id", "item_key", "error_type", pl.col("message").str.slice(0, 300)
    ) if failures.height else failures
    assessment.tables["runs"] = runs
    assessment.tables["suite_check"] = suite_checks(options.suites)
    if held_emissions.height:
        _add_ceiling(assessment, outcomes, held_emissions, options.suites, seed)
    timed("analyse", stage_started)
    _stage(progress, "analyse", 1, 1)
    backlog = _backlog(runs)
    reports = [r for r in (report_nominal, report_stress, report_ceiling) if r is not None]
    assessment.summary.update(
        {
            "dataset": loaded.dataset.name,
            "dataset_kind": loaded.dataset.kind,
            "dataset_origin": _dataset_origin(loaded.dataset),
            "climate_source": enumerated.scenario_set.climate_source,
            "profile": profile.name,
            "profile_settings": asdict(profile),
            "controllers": [BASELINE, *candidates],
            "candidates": candidates,
            "seeds": profile.seeds,
            "horizon_s": profile.horizon_steps * 0.5,
            "suite": options.suites[0],
            "suites": list(options.suites),
            "executor": options.executor,
            "workers": options.workers,
            "queue_statistic": queue_statistic,
            "simulations": int(runs.height),
            "simulations_planned": len(tasks) + stress_count + len(held_tasks),
            "stress_simulations": stress_count,
            "ceiling_simulations": len(held_tasks),
            "simulations_failed": int(failures["item_key"].n_unique()) if failures.height else 0,
            "chunks": sum(r.chunks_total for r in reports),
            "chunks_resumed": sum(r.chunks_skipped for r in reports),
            "estimated_s": estimate_s,
            "wall_s": time.perf_counter() - started,
            "stage_s": timings,
            "notes": notes,
            "missing_policies": missing_policies,
            "safety_intersections": len(safety_ids),
            "insertion_backlog": backlog,
            "provenance": provenance(options, candidates, seed),
            "ecorust_version": _version(),
        }
    )
    write_tables(assessment, output)
    write_geojson(assessment, approaches, output, _approach_geometry(loaded, chosen_ids))
    if report:
        _stage(progress, "report", 0, 1)
        stage_started = time.perf_counter()
        from ecorust.report import write_report

        write_report(output)
        timed("report", stage_started)
        _stage(progress, "report", 1, 1)
    assessment.summary["stage_s"] = timings
    assessment.summary["wall_s"] = time.perf_counter() - started
    _write_summary(assessment.summary, output)
    return assessment


def _add_ceiling(assessment: Assessment, outcomes: Outcomes, held: pl.DataFrame, suites: Sequence[str], seed: int) -> None:
    """The ceiling tables, a ``ceiling`` column in ``spatial``, and the summary's ``ceiling`` rows."""
    headline = _headline(assessment.selection.chosen)
    city, per_intersection = ceiling_tables(
        headline, outcomes.seed_co2, held, suites, hour_weights=DEFAULT_HOUR_WEIGHTS,
        effectiveness=assessment.tables.get("suite_effectiveness"), seed=seed,
    )
    assessment.tables["ceiling"] = city
    assessment.tables["ceiling_by_intersection"] = per_intersection
    spatial = assessment.tables.get("spatial", pl.DataFrame())
    if spatial.height and per_intersection.height and "intersection_id" in spatial.columns:
        assessment.tables["spatial"] = spatial.join(
            per_intersection.select(pl.col("intersection_id").cast(spatial.schema["intersection_id"]), "ceiling"),
            on="intersection_id", how="left",
        )
    assessment.summary["ceiling"] = city.to_dicts() if city.height else []


def _backlog(runs: pl.DataFrame) -> dict[str, Any]:
    """Vehicles demanded and never inserted over the nominal runs, and the runs flagged for it."""
    if runs.is_empty() or "vehicles_demanded" not in runs.columns:
        return {}
    nominal = runs.filter(pl.col("inflow_increase_pct") == 0)
    demanded = float(nominal["vehicles_demanded"].fill_null(0).sum())
    never = float(nominal["vehicles_never_inserted"].fill_null(0).sum())
    from ecorust.sumo.backlog import BACKLOG_FLAG_SHARE

    flagged = nominal.filter(pl.col("vehicles_never_inserted") > BACKLOG_FLAG_SHARE * pl.col("vehicles_demanded"))
    return {"vehicles_demanded": demanded, "vehicles_never_inserted": never,
            "share": never / demanded if demanded else 0.0, "runs_flagged": int(flagged.height),
            "runs": int(nominal.height), "flag_share": BACKLOG_FLAG_SHARE}


def _dataset_origin(dataset) -> str:
    """``real``, ``synthetic`` or ``unknown`` (:attr:`ecorust.datasets.Dataset.origin`)."""
    return str(getattr(dataset, "origin", "unknown"))
