"""Held-out evaluation of trained policies against ``human`` and ``glosa`` (the learning target).

The issue's target: on 20 held-out environments of the trained class (never sampled in
training, :func:`ecorust.rl.training.split_environments`) with 5 seeds each, the policy at
100 % adoption cuts CO2 per vehicle by ≥ 15 % against ``human`` with throughput ≥ the
baseline's in ≥ 95 % of environments, and beats ``glosa``; at 20 % adoption the cut is ≥ 5 %.

Each run is a full :func:`ecorust.sumo.run` (50 warm-up steps, 1,500 measured steps by default)
of the environment's synthetic scenario; CO2 per vehicle is the run's ``co2_g_per_vehicle``
(all vehicles on the modeled approaches, default condition) and throughput its
``throughput_vph`` (see :mod:`ecorust.sumo.metrics`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np
import polars as pl

__all__ = ["evaluate_controllers", "summarise_evaluation", "evaluation_intervals", "signal_free_bound"]

logger = logging.getLogger(__name__)


def evaluate_controllers(
    partition: int | str,
    controllers: Mapping[str, str],
    environments: Sequence[int] | None = None,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    workers: int = 2,
    horizon_steps: int = 1500,
) -> pl.DataFrame:
    """Run every (environment, seed, controller) and collect CO2 per vehicle and throughput.

    Parameters
    ----------
    partition
        Partition id or name (its grid and adoption level).
    controllers
        Label → controller spec (``human``, ``glosa``, ``policy:PATH``).
    environments
        Grid row ids (default the 20 held-out ones).
    seeds
        Simulation seeds per environment.
    workers
        Simulation processes.
    horizon_steps
        Measured steps per run.

    Returns
    -------
    polars.DataFrame
        ``environment, seed, controller, co2_g_per_vehicle, throughput_vph, delay_s, stops, failed``.
    """
    from ecorust import scenarios
    from ecorust.rl.env import _resolve_partition
    from ecorust.rl.training import split_environments
    from ecorust.sumo import run_many, training_scenario
    from ecorust.sumo.metrics import run_co2_per_vehicle

    partition_id = _resolve_partition(partition)
    grid = scenarios.training_grid(partition_id)
    if environments is None:
        environments = split_environments(grid.height)[1].tolist()
    tasks, labels = [], []
    for environment in environments:
        row = grid.row(int(environment), named=True)
        scenario = training_scenario(
            row, penetration=float(row["penetration"]), horizon_steps=horizon_steps,
            key=f"{scenarios.partition_name(partition_id)}/env{environment}",
        )
        for seed in seeds:
            for label, spec in controllers.items():
                tasks.append((scenario, spec, int(seed)))
                labels.append((int(environment), int(seed), label))
    results = run_many(tasks, workers=workers, isolate=True, safety=False)
    rows = []
    for (environment, seed, label), result in zip(labels, results):
        co2 = run_co2_per_vehicle(result)  # the one definition (ecorust.sumo.metrics.co2_per_vehicle)
        metrics = result.metrics or {}
        rows.append(
            {
                "environment": environment,
                "seed": seed,
                "controller": label,
                "co2_g_per_vehicle": co2,
                "throughput_vph": float(metrics.get("throughput_vph", np.nan)),
                "delay_s": float(metrics.get("delay_s", np.nan)),
                "stops": float(metrics.get("stops", np.nan)),
                "failed": bool(result.failed),
            }
        )
    return pl.DataFrame(rows)


def summarise_evaluation(frame: pl.DataFrame, baseline: str = "human") -> pl.DataFrame:
    """Per controller: CO2 cut vs the baseline and the share of environments keeping throughput.

    ``co2_cut_pct`` = 1 − mean CO2 per vehicle / baseline's (over all environment-seeds);
    ``co2_cut_env_median_pct`` the median over environments of the per-environment cut (seed
    means); ``throughput_ok_share`` the share of environments whose seed-mean throughput is at
    least the baseline's (within 0.5 %, one vehicle in ~200, as throughput counts whole
    vehicles).
    """
    per_env = frame.group_by("environment", "controller").agg(
        pl.col("co2_g_per_vehicle").mean(), pl.col("throughput_vph").mean()
    )
    base = per_env.filter(pl.col("controller") == baseline).select(
        "environment", pl.col("co2_g_per_vehicle").alias("base_co2"), pl.col("throughput_vph").alias("base_tp")
    )
    joined = per_env.join(base, on="environment")
    summary = joined.group_by("controller").agg(
        (1.0 - pl.col("co2_g_per_vehicle").mean() / pl.col("base_co2").mean()).mul(100).alias("co2_cut_pct"),
        (1.0 - pl.col("co2_g_per_vehicle") / pl.col("base_co2")).median().mul(100).alias("co2_cut_env_median_pct"),
        (pl.col("throughput_vph") >= pl.col("base_tp") * 0.995).mean().alias("throughput_ok_share"),
        pl.col("co2_g_per_vehicle").mean().alias("co2_g_per_vehicle"),
        pl.col("throughput_vph").mean().alias("throughput_vph"),
        pl.len().alias("environments"),
    )
    return summary.sort("controller")


def evaluation_intervals(
    frame: pl.DataFrame, baseline: str = "human", reference: str | None = "plan", draws: int = 4000, seed: int = 0,
) -> pl.DataFrame:
    """CO2 cut and throughput change against ``baseline`` with 95 % bootstrap intervals over environments.

    The unit of the bootstrap is the environment (with all its seeds; the runs of one
    environment share its demand). Per controller: ``co2_cut_pct`` = 100·(1 − Σ CO2/veh / Σ the
    baseline's) over the resampled environments' seed means, with ``co2_cut_low``/``high``;
    ``throughput_pct`` the change of mean throughput, likewise; and, where ``reference`` (e.g.
    ``plan``) is in the frame, ``minus_reference_pts`` = its cut subtracted from this one's, in
    points, paired (the same resamples), with ``minus_reference_low``/``high``. A policy is at
    least as good as the reference within the interval when ``minus_reference_high ≥ 0``.
    """
    per_env = frame.filter(~pl.col("failed")).group_by("environment", "controller").agg(
        pl.col("co2_g_per_vehicle").mean(), pl.col("throughput_vph").mean()
    )
    wide = {
        column: per_env.pivot(on="controller", index="environment", values=column).sort("environment").drop_nulls()
        for column in ("co2_g_per_vehicle", "throughput_vph")
    }
    if baseline not in wide["co2_g_per_vehicle"].columns:
        raise ValueError(f"baseline `{baseline}` is not in the evaluation")
    environments = wide["co2_g_per_vehicle"].height
    picks = np.random.default_rng(seed).integers(0, environments, size=(draws, environments))

    def change(column: str, label: str) -> tuple[float, np.ndarray]:
        values, base = wide[column][label].to_numpy(), wide[column][baseline].to_numpy()
        point = 100.0 * (1.0 - values.sum() / base.sum())
        return point, 100.0 * (1.0 - values[picks].sum(axis=1) / base[picks].sum(axis=1))

    controllers = [c for c in wide["co2_g_per_vehicle"].columns if c not in ("environment", baseline)]
    ref = change("co2_g_per_vehicle", reference) if reference in controllers else None
    rows = []
    for label in controllers:
        cut, cut_draws = change("co2_g_per_vehicle", label)
        through, through_draws = change("throughput_vph", label)
        row = {
            "controller": label, "environments": environments,
            "co2_cut_pct": cut, "co2_cut_low": float(np.percentile(cut_draws, 2.5)), "co2_cut_high": float(np.percentile(cut_draws, 97.5)),
            # change(throughput) is 100·(1 − x/base); the change of throughput is its negative.
            "throughput_pct": -through, "throughput_low": -float(np.percentile(through_draws, 97.5)),
            "throughput_high": -float(np.percentile(through_draws, 2.5)),
        }
        if ref is not None:
            difference = cut_draws - ref[1]
            row.update(minus_reference_pts=cut - ref[0], minus_reference_low=float(np.percentile(difference, 2.5)),
                       minus_reference_high=float(np.percentile(difference, 97.5)))
        rows.append(row)
    return pl.DataFrame(rows)


def _complete_vehicle_co2(result, suite) -> pl.DataFrame:
    """``vehicle_id, leg, co2_g`` of the run's complete traversals (``result.vehicles["complete"]``)."""
    complete = result.vehicles.filter(pl.col("complete")).select("vehicle_id", pl.col("origin").alias("leg"))
    columns = ["scenario_key", "vehicle_id", "t", "speed", "accel", "grade", "vehicle_class", "fuel", "model_year"]
    trajectories = result.trajectories.filter(pl.col("vehicle_id").is_in(complete["vehicle_id"].implode()))
    scored = suite.score(trajectories.select(columns), by=["vehicle_id"])
    return complete.join(scored.select("vehicle_id", "co2_g"), on="vehicle_id")


def signal_free_bound(
    partition: int | str,
    environments: Sequence[int] | None = None,
    seeds: Sequence[int] = (0,),
    workers: int = 2,
    horizon_steps: int = 1500,
) -> pl.DataFrame:
    """How much CO2 per vehicle the signal costs human drivers: an upper bound for eco-driving at it.

    For every environment and seed, three ``human`` runs of the same demand: the environment as
    it is, then with legs A/C under a green longer than the run (B/D red throughout), then the
    converse. CO2 per vehicle is the mean over vehicles that crossed the modeled approaches
    inside the window (scored with ``neuralmoves`` at the default condition, as in
    :func:`evaluate_controllers`). ``free`` pools the A/C vehicles of the second run with the B/D
    vehicles of the third: every vehicle drives the same roads, speed limits and demand but never
    meets a red light. ``bound_pct = 1 − free / signal``: no signal-aware controller that keeps to
    the speed limit profile of human drivers can cut more (it can only remove the stops and
    slow-downs the signal causes, and these runs have none).

    Returns
    -------
    polars.DataFrame
        ``environment, seed, signal_g_per_vehicle, free_g_per_vehicle, bound_pct, vehicles_signal, vehicles_free``.
    """
    from ecorust import scenarios
    from ecorust.emissions import load_suite
    from ecorust.exceptions import SimulationError
    from ecorust.rl.env import _resolve_partition
    from ecorust.rl.training import split_environments
    from ecorust.sumo import run_many, training_scenario

    partition_id = _resolve_partition(partition)
    grid = scenarios.training_grid(partition_id)
    if environments is None:
        environments = split_environments(grid.height)[1].tolist()
    tasks, labels = [], []
    name = scenarios.partition_name(partition_id)
    for environment in environments:
        row = dict(grid.row(int(environment), named=True))
        long_s = float(horizon_steps) + 1000.0
        variants = {
            "signal": row,
            "free_ac": {**row, "green_s": long_s, "offset": 0.0},
            "free_bd": {**row, "green_s": 1.0, "red_s": long_s, "offset": 0.0},
        }
        for label, values in variants.items():
            scenario = training_scenario(values, penetration=float(row["penetration"]), horizon_steps=horizon_steps, key=f"{name}/env{environment}/{label}")
            for seed in seeds:
                tasks.append((scenario, "human", int(seed)))
                labels.append((int(environment), int(seed), label))
    results = run_many(tasks, workers=workers, isolate=True, safety=False, score_emissions=False)
    suite = load_suite("neuralmoves")
    per_run: dict[tuple[int, int], dict[str, pl.DataFrame]] = {}
    for (environment, seed, label), result in zip(labels, results):
        if result.failed:
            raise SimulationError(f"signal-free bound: run `{label}`, seed {seed} failed: {result.error}", scenario_key=f"env{environment}/{label}")
        per_run.setdefault((environment, seed), {})[label] = _complete_vehicle_co2(result, suite)
    rows = []
    for (environment, seed), runs in per_run.items():
        signal = runs["signal"]
        free = pl.concat([runs["free_ac"].filter(pl.col("leg").is_in(["A", "C"])), runs["free_bd"].filter(pl.col("leg").is_in(["B", "D"]))])
        signal_mean, free_mean = float(signal["co2_g"].mean()), float(free["co2_g"].mean())
        rows.append({
            "environment": environment, "seed": seed, "signal_g_per_vehicle": signal_mean, "free_g_per_vehicle": free_mean,
            "bound_pct": 100.0 * (1.0 - free_mean / signal_mean), "vehicles_signal": signal.height, "vehicles_free": free.height,
        })
    return pl.DataFrame(rows).sort("environment", "seed")
