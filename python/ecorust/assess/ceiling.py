"""The signal-free ceiling inside the assessment (``ecorust assess --ceiling``).

How much CO2 per vehicle the signals of the modelled intersections cost human drivers: the
construction of :mod:`ecorust.sumo.ceiling` (every signal group held green in turn, the same
seed ⇒ the same demand and vehicles; ``free`` pools, per leg, the vehicles of the run in which
that leg was held green), run for every intersection, hour and seed of the assessment's baseline,
scored under every suite of the assessment on the headline block (today's fleet, all-weather
average per season).

``ceiling = 1 − mean(free) / mean(signal)`` over the same scenarios and with the same annual hour
weights as the headline E, and the same two-stage bootstrap (intersections, then the common-
random-number seeds per intersection and hour) for its 95 % interval
(:func:`ecorust.assess.uncertainty.bootstrap_effectiveness`). No controller that keeps to the
human speed profile on the way out can save more than the signal costs; ``captured`` = E at full
adoption / ceiling says how much of it the chosen controllers get.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

import polars as pl

from ecorust.assess.effectiveness import annual_weights
from ecorust.assess.tasks import BASELINE, SimulationTask, held_groups, ice_powertrains
from ecorust.assess.uncertainty import bootstrap_effectiveness, seed_matrix

__all__ = ["HELD_GREEN", "ceiling_tables", "ceiling_tasks"]

HELD_GREEN = "held green"
"""The pseudo-controller of the ceiling rows (human drivers, no red light)."""

_SCENARIO_KEYS = ["intersection_id", "hour", "condition", "powertrain"]


def ceiling_tasks(tasks: Sequence[SimulationTask], conditions: Sequence[tuple[str, float, float]]) -> list[SimulationTask]:
    """The held-green runs of the scored nominal baseline runs among ``tasks``.

    One task per (baseline run, signal group), with the baseline run's seed (the same demand),
    scored under every suite of the task on ``conditions`` and today's fleet (``ice``) only, no
    SSM device. Groups come from each intersection's network (read once per intersection).
    """
    groups_of: dict[str, list[tuple[str, ...]]] = {}
    out = []
    for task in tasks:
        if task.controller != BASELINE or task.inflow_increase_pct or not task.score:
            continue
        if task.intersection_id not in groups_of:
            groups_of[task.intersection_id] = held_groups(task)
        ice = ice_powertrains(task.powertrains)
        for group in groups_of[task.intersection_id]:
            run_id = f"{task.intersection_id}/{task.hour}/held-{'+'.join(group)}/{BASELINE}/s{task.replicate}/r0"
            out.append(replace(task, run_id=run_id, held_group=group, safety=False, conditions=tuple(conditions),
                               secondary_conditions=None, powertrains=ice))
    return out


def _free_per_seed(emissions: pl.DataFrame) -> pl.DataFrame:
    """Held-green runs → ``intersection_id, hour, condition, powertrain, suite, replicate,
    co2_g_per_vehicle, vehicles`` (the legs' vehicles pooled over the groups)."""
    return (
        emissions.filter(pl.col("vehicles_complete") > 0)
        .group_by(*_SCENARIO_KEYS, "suite", "replicate")
        .agg(
            grams=(pl.col("co2_g_per_vehicle").cast(pl.Float64) * pl.col("vehicles_complete")).sum(),
            vehicles=pl.col("vehicles_complete").sum(),
            groups=pl.len(),
        )
        .with_columns(co2_g_per_vehicle=pl.col("grams") / pl.col("vehicles"))
        .drop("grams")
    )


def ceiling_tables(
    headline: pl.DataFrame,
    seed_co2: pl.DataFrame,
    held: pl.DataFrame,
    suites: Sequence[str],
    *,
    hour_weights: Mapping[str, float],
    effectiveness: pl.DataFrame | None = None,
    baseline: str = BASELINE,
    replicates: int = 2000,
    seed: int = 0,
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The ceiling per suite (city) and per intersection (default suite).

    Parameters
    ----------
    headline
        The headline scenarios of the selection (``scenario_id``, ``city``, ``intersection_id``,
        ``hour``, ``penetration``, ``condition``, ``powertrain``); the ceiling does not depend on
        the adoption level, so the scenarios of one level are used.
    seed_co2
        ``scenario_id, controller, suite, replicate, co2_g_per_vehicle`` (the baseline's rows).
    held
        The ``emissions`` table of the held-green runs (:func:`ceiling_tasks`).
    suites
        The suites, default first.
    hour_weights
        The annual average's hour weights (as the headline E).
    effectiveness
        The ``suite_effectiveness`` table; with it the city table adds ``captured`` (E at the
        highest adoption level / ceiling).

    Returns
    -------
    (polars.DataFrame, polars.DataFrame)
        ``suite, default, ceiling, ceiling_low, ceiling_high, signal_g_per_vehicle,
        free_g_per_vehicle, intersections, seeds[, captured]`` and ``intersection_id, ceiling,
        ceiling_low, ceiling_high`` (seeds resampled; default suite).
    """
    if headline.is_empty() or held.is_empty():
        return pl.DataFrame(), pl.DataFrame()
    level = headline["penetration"].max()
    scenarios = headline.filter(pl.col("penetration") == level).select(
        "scenario_id", *[c for c in ("city",) if c in headline.columns], *_SCENARIO_KEYS, "penetration"
    ).unique("scenario_id", maintain_order=True)
    if "city" not in scenarios.columns:
        scenarios = scenarios.with_columns(city=pl.lit(""))
    weighted = annual_weights(scenarios, ["city"], hour_weights)
    free = _free_per_seed(held.with_columns(pl.col("intersection_id").cast(pl.String)))
    free_rows = scenarios.select("scenario_id", *_SCENARIO_KEYS).join(free, on=_SCENARIO_KEYS, how="inner").select(
        "scenario_id", pl.lit(HELD_GREEN).alias("controller"), "suite", "replicate", "co2_g_per_vehicle"
    )
    chosen = scenarios.select("scenario_id", chosen_controller=pl.lit(HELD_GREEN))
    base = seed_co2.filter(pl.col("controller") == baseline).join(scenarios.select("scenario_id"), on="scenario_id", how="semi")
    top = {}
    if effectiveness is not None and effectiveness.height and "suite" in effectiveness.columns:
        best = effectiveness.filter(pl.col("penetration") == effectiveness["penetration"].max())
        top = dict(zip(best["suite"].to_list(), best["effectiveness"].to_list(), strict=True))
    rows, per_intersection = [], pl.DataFrame()
    for index, suite in enumerate(suites):
        co2 = pl.concat([base.filter(pl.col("suite") == suite).select(free_rows.columns),
                         free_rows.filter(pl.col("suite") == suite)])
        matrix = seed_matrix(chosen, co2, baseline=baseline).drop_nulls(["baseline_co2", "chosen_co2"])
        if matrix.is_empty():
            continue
        present = weighted.join(matrix.select("scenario_id").unique(), on="scenario_id", how="semi")
        ci = bootstrap_effectiveness(present, matrix, ["city"], weight="_weight", replicates=replicates, seed=seed)
        if ci.is_empty():
            continue
        means = present.join(matrix.group_by("scenario_id").agg(pl.col("baseline_co2", "chosen_co2").mean()),
                             on="scenario_id").select(
            signal_g_per_vehicle=(pl.col("baseline_co2") * pl.col("_weight")).sum() / pl.col("_weight").sum(),
            free_g_per_vehicle=(pl.col("chosen_co2") * pl.col("_weight")).sum() / pl.col("_weight").sum(),
        )
        row = ci.rename({"effectiveness": "ceiling", "effectiveness_low": "ceiling_low",
                         "effectiveness_high": "ceiling_high"}).hstack(means).with_columns(
            suite=pl.lit(suite), default=pl.lit(index == 0))
        if suite in top and top[suite] is not None:
            row = row.with_columns(captured=pl.lit(top[suite]) / pl.col("ceiling"), captured_at=pl.lit(level))
        rows.append(row)
        if index == 0:
            by_intersection = annual_weights(
                scenarios.join(matrix.select("scenario_id").unique(), on="scenario_id", how="semi"),
                ["intersection_id"], hour_weights,
            )
            per_intersection = bootstrap_effectiveness(by_intersection, matrix, ["intersection_id"], weight="_weight",
                                                       replicates=replicates, seed=seed + 1)
            if per_intersection.height:
                per_intersection = per_intersection.rename(
                    {"effectiveness": "ceiling", "effectiveness_low": "ceiling_low", "effectiveness_high": "ceiling_high"}
                ).select("intersection_id", "ceiling", "ceiling_low", "ceiling_high", "seeds").sort("intersection_id")
    if not rows:
        return pl.DataFrame(), per_intersection
    table = pl.concat(rows, how="diagonal_relaxed")
    first = ["suite", "default", "ceiling", "ceiling_low", "ceiling_high", "signal_g_per_vehicle", "free_g_per_vehicle"]
    return table.select(*first, *[c for c in table.columns if c not in first and c != "city"]), per_intersection
