"""Issue-12 measurement: E of glosa/anticipate and the signal-free ceiling on real SLC intersections,
under every emission suite, at 100 % and 20 % adoption.

For each intersection and seed: one ``human`` run (the baseline; human drivers ignore the
adoption level), ``glosa`` and ``anticipate`` at each adoption level, and the held-green runs
of :mod:`ecorust.sumo.ceiling`. Every run's trajectories are scored under every suite (a
re-score, :mod:`ecorust.sumo.compare`). Results per run go to ``OUT/runs.parquet`` after every
intersection (a killed run keeps what it finished); the summary — regional
E = 1 − mean(controller) / mean(human) over intersection × seed, and the ceiling
1 − mean(free) / mean(signal), each with a 95 % bootstrap interval over intersections (2,000
resamples, seeded) — is printed and written to ``OUT/summary.csv``.

Usage::

    .venv/bin/python scripts/measure_issue12.py --intersections 0,4,8 --seeds 3 --horizon 600 --out /tmp/m12

``--optimum`` adds the per-vehicle optimum of every human run (:mod:`ecorust.control.optimum`);
``--controllers ""`` with ``--optimum`` measures the human runs, the ceiling and the optimum only.
``--hour off_peak`` measures the off-peak demand (default peak). ``--no-yield`` turns off
:attr:`ecorust.sumo.Scenario.yield_to_lane_changes` (controlled vehicles then ignore the lane changes they
block, as in runs before 2026-12-24). ``--no-lift`` turns off :attr:`ecorust.sumo.Scenario.lift_accel_limit`
(controlled vehicles then accelerate no faster than their human IDM, as in runs before session 17 of
2026-12-24). ``--human-from DIR`` reuses the ``human`` rows of an earlier ``DIR/runs.parquet`` (same hour, horizon, seeds,
suites and scenario key; an error names the intersection whose rows are missing) instead of re-running them:
human drivers are not commanded, so their runs do not depend on the controller code (needs ``--no-ceiling``,
not with ``--optimum`` or ``--safety``). ``--safety`` runs SUMO's SSM
device and adds, per controller and adoption level, the mean conflicts per run, mean minimum
TTC, mean maximum DRAC and the mean number of severe conflicts (minimum TTC < 1.5 s,
``ttc_severe``) per run (the ``human`` row holds the baseline's), and each one's change against
``human`` (controller − human, paired by intersection and seed, 95 % bootstrap interval over
intersections: ``conflicts_diff``, ``_low``, ``_high``, likewise ``ttc_min_s``, ``drac_max_mps2``
and ``ttc_severe``);
``--paired "A|B;…"`` adds E(A) − E(B) in points for each pair of controller specs, paired by
intersection and seed, with a 95 % bootstrap over intersections (``OUT/paired.csv``; with
``--combine`` too);
``--select "A;B"`` adds E of the study's zero-shot choice: per intersection, the controller among A, B
and ``human`` of lowest CO2 per vehicle that keeps throughput and does not raise the upstream wait against
``human`` (paired rule of :func:`ecorust.assess.constraints.paired_tests`), chosen on the seeds it is
scored on (as the study does) and, as a check on that in-sample choice, on the other half of the seeds
(``OUT/selection.csv``; with ``--combine`` too);
every row also has the throughput change
(Σ vehicles through the stop lines / Σ of ``human``, over intersection × seed, with its 95 %
bootstrap interval over intersections), the upstream waiting time, and E net of the change in upstream
waiting priced at idle (``e_net_pct``, ``e_net_low``, ``e_net_high``; :func:`net_of_wait`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import polars as pl

from ecorust.control.optimum import per_vehicle_optimum
from ecorust.emissions import load_suite
from ecorust.sumo import dataset_scenario, run_many
from ecorust.sumo.ceiling import ceiling_table, held_green_scenarios
from ecorust.sumo.compare import rescore

SUITES = ("neuralmoves", "study", "hbefa4")


#: The SSM measures of a run (``ecorust.sumo.metrics``, with ``--safety``).
# ``ttc_severe`` last: summaries of runs made before it existed keep their intervals to the bit.
SAFETY = ("conflicts", "ttc_min_s", "drac_max_mps2", "ttc_severe")

#: Per-run metrics kept beside the CO2 (``ecorust.sumo.metrics``; the SSM ones with ``--safety``).
METRICS = ("vehicles_demanded", "vehicles_never_inserted", "backlog_share", "backlog_flagged", "throughput_vph",
           "upstream_wait_s", *SAFETY)


def measure_intersection(intersection: str, seeds: list[int], horizon: int, adoption: list[float], controllers: list[str],
                         idm: str | None, workers: int, suites, ceiling: bool = True,
                         optimum: bool = False, hour: str = "peak",
                         safety: bool = False, yield_to_lane_changes: bool = True, lift_accel_limit: bool = True,
                         human: pl.DataFrame | None = None,
                         ) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    base = dataset_scenario("salt-lake-city", intersection, hour=hour, penetration=1.0, horizon_steps=horizon,
                            idm_source=idm, yield_to_lane_changes=yield_to_lane_changes,
                            lift_accel_limit=lift_accel_limit)
    reused = None if human is None else reused_human(human, intersection, base.key, seeds, [suite.name for suite in suites])
    tasks = [] if reused is not None else [(base, "human", seed) for seed in seeds]
    for level in adoption:
        scenario = dataset_scenario("salt-lake-city", intersection, hour=hour, penetration=level, horizon_steps=horizon,
                                    idm_source=idm, yield_to_lane_changes=yield_to_lane_changes,
                                    lift_accel_limit=lift_accel_limit)
        tasks += [(scenario, controller, seed) for controller in controllers for seed in seeds]
    held = held_green_scenarios(base) if ceiling else []
    first_held = len(tasks)
    tasks += [(variant, "human", seed) for seed in seeds for _, variant in held]
    results = run_many(tasks, workers=workers, safety=safety, score_emissions=False)
    runs = rescore(results[:first_held], suites).with_columns(pl.lit(intersection).alias("intersection"))
    metrics = pl.DataFrame([
        {"scenario_key": result.scenario_key, "controller": result.controller, "seed": result.seed,
         "failed": result.failed, **{key: _number(result.metrics.get(key)) for key in METRICS}}
        for result in results[:first_held]
    ])
    runs = runs.join(metrics, on=["scenario_key", "controller", "seed"], how="left")
    runs = runs.join(idle_rates(results[:first_held], suites), on=["suite", "scenario_key", "controller", "seed"], how="left")
    if reused is not None:
        runs = pl.concat([reused, runs], how="diagonal_relaxed")
    optima = []
    if optimum:
        for result in results[: len(seeds)]:
            for suite in suites:
                frame = per_vehicle_optimum(result, suite) if not result.failed else pl.DataFrame()
                if frame.height:
                    optima.append(frame.with_columns(suite=pl.lit(suite.name), seed=pl.lit(int(result.seed)),
                                                     intersection=pl.lit(intersection)))
    optima_frame = pl.concat(optima, how="diagonal_relaxed") if optima else pl.DataFrame()
    ceilings = []
    for position, seed in enumerate(seeds if held else []):
        chunk = results[first_held + position * len(held): first_held + (position + 1) * len(held)]
        if results[position].failed or any(result.failed for result in chunk):
            continue
        table = ceiling_table(results[position], [(group, result) for (group, _), result in zip(held, chunk)], suites)
        ceilings.append(table.with_columns(pl.lit(int(seed)).alias("seed"), pl.lit(intersection).alias("intersection")))
    return runs, (pl.concat(ceilings) if ceilings else pl.DataFrame()), optima_frame


def reused_human(human: pl.DataFrame, intersection: str, key: str, seeds: list[int], suites: list[str]) -> pl.DataFrame:
    """The ``human`` rows of ``intersection`` from an earlier ``runs.parquet`` (``--human-from``): one per seed
    and suite, of the same scenario key (same hour, horizon and scenario settings); an error names what is
    missing. Human drivers are not commanded, so their runs do not depend on the controller code."""
    rows = human.filter((pl.col("controller") == "human") & (pl.col("intersection") == intersection)
                        & (pl.col("scenario_key") == key) & pl.col("seed").is_in(seeds) & pl.col("suite").is_in(suites))
    found = set(zip(rows["seed"].to_list(), rows["suite"].to_list()))
    missing = [(seed, suite) for seed in seeds for suite in suites if (seed, suite) not in found]
    if missing or rows.height != len(found):
        raise SystemExit(f"--human-from: intersection {intersection}, scenario {key}: "
                         f"{'missing (seed, suite) ' + str(missing[:4]) if missing else 'duplicate rows'}")
    return rows


def idle_rates(results, suites) -> pl.DataFrame:  # noqa: ANN001
    """Per human run and suite, ``idle_g_per_s``: the mean idle CO2 rate (g/s) of the run's demand (its
    vehicles' class, fuel and model year) under the suite, averaged over the scoring conditions; the price of
    a second of upstream waiting in E net of the upstream wait (:func:`net_of_wait`, which reads the human
    run's rate only, so the controllers' runs, on the same demand, get none)."""
    from ecorust.emissions import DEFAULT_CONDITIONS

    rows = []
    for result in results:
        if result.failed or not result.vehicles.height or result.controller != "human":
            continue
        vehicles = result.vehicles
        for suite in suites:
            models = np.asarray(suite.model_index(vehicles["vehicle_class"], vehicles["fuel"], vehicles["model_year"]))
            zero = np.zeros(len(models))
            rates = [np.mean(suite.rate_g_per_s(zero, zero, zero, models, float(t), float(h)))
                     for t, h in DEFAULT_CONDITIONS.select("temperature_c", "humidity_pct").iter_rows()]
            rows.append({"suite": suite.name, "scenario_key": result.scenario_key, "controller": result.controller,
                         "seed": int(result.seed), "idle_g_per_s": float(np.mean(rates))})
    return pl.DataFrame(rows, schema={"suite": pl.String, "scenario_key": pl.String, "controller": pl.String,
                                      "seed": pl.Int64, "idle_g_per_s": pl.Float64})


def net_of_wait(group: pl.DataFrame, human: pl.DataFrame, rng: np.random.Generator) -> dict[str, float]:
    """E net of the upstream wait: each run's CO2 per vehicle charged the idle CO2 of the change in its mean
    upstream wait against the human run of the same intersection and seed,
    ``100·(1 − Σ (g + I·(W − W_human)) / Σ g_human)`` over intersection × seed (I: the human run's
    ``idle_g_per_s``), with a 95 % bootstrap over intersections: ``e_net_pct``, ``e_net_low``, ``e_net_high``.
    E counts only the vehicles that complete the approach, so a controller that keeps vehicles from
    entering it (an insertion backlog, a halt on the ghost's feeder) gains E for nothing; the study's
    assessment has the constraint "no extra waiting upstream" for this reason. Nothing when a run lacks the
    wait or the rate (runs measured before 2026-12-24)."""
    needed = ("upstream_wait_s", "idle_g_per_s")
    if any(column not in frame.columns for frame in (group, human) for column in needed):
        return {}
    joined = group.select("intersection", "seed", "co2_g_per_vehicle", "upstream_wait_s").join(
        human.select("intersection", "seed", pl.col("upstream_wait_s").alias("human_wait"),
                     pl.col("idle_g_per_s").alias("idle"), pl.col("co2_g_per_vehicle").alias("human_g")),
        on=["intersection", "seed"])
    if not joined.height or any(joined[column].null_count() for column in ("upstream_wait_s", "human_wait", "idle")):
        return {}
    joined = joined.with_columns(net=pl.col("co2_g_per_vehicle") + pl.col("idle") * (pl.col("upstream_wait_s") - pl.col("human_wait")))
    point, low, high = bootstrap_ratio(per_intersection(joined, "net"), per_intersection(joined, "human_g"), rng)
    return {"e_net_pct": point, "e_net_low": low, "e_net_high": high}


def _number(value) -> float | None:  # noqa: ANN001
    return None if value is None else float(value)


def with_adoption(runs: pl.DataFrame) -> pl.DataFrame:
    """``runs`` with ``adoption``, the adoption level read from the scenario key (``…/p0.2``)."""
    return runs.with_columns(adoption=pl.col("scenario_key").str.extract(r"/p([0-9.]+)$").cast(pl.Float64))


def per_intersection(frame: pl.DataFrame, column: str) -> dict:
    """The values of ``column`` per intersection, in seed order (the bootstrap's unit)."""
    return {key: part.sort("seed")[column].to_numpy() for (key,), part in frame.group_by("intersection")}


def bootstrap_ratio(numerator: dict, denominator: dict, rng: np.random.Generator, draws: int = 2000) -> tuple[float, float, float]:
    """100·(1 − Σ num / Σ den) with a bootstrap over intersections (keys), each with its seeds."""
    keys = sorted(set(numerator) & set(denominator))
    num = np.array([np.sum(numerator[key]) for key in keys])
    den = np.array([np.sum(denominator[key]) for key in keys])
    point = 100.0 * (1.0 - num.sum() / den.sum())
    picks = rng.integers(0, len(keys), size=(draws, len(keys)))
    values = 100.0 * (1.0 - num[picks].sum(axis=1) / den[picks].sum(axis=1))
    return float(point), float(np.percentile(values, 2.5)), float(np.percentile(values, 97.5))


def traffic(group: pl.DataFrame, human: pl.DataFrame, rng: np.random.Generator) -> dict[str, float | None]:
    """Throughput change against ``human`` (%, 95 % bootstrap over intersections), upstream wait, and
    the SSM measures (means over runs) where the runs have them."""
    out: dict[str, float | None] = {}
    if "throughput_vph" in group.columns and group["throughput_vph"].null_count() < group.height:
        through = [per_intersection(frame.with_columns(pl.col("throughput_vph").fill_null(0.0)), "throughput_vph")
                   for frame in (group, human)]
        # bootstrap_ratio gives 100·(1 − Σ group / Σ human); the change is its negative.
        point, low, high = bootstrap_ratio(*through, rng)
        out.update(throughput_pct=-point, throughput_low=-high, throughput_high=-low)
    for column in ("upstream_wait_s", *SAFETY):
        if column in group.columns:
            out[column] = None if group[column].null_count() == group.height else float(group[column].mean())
    return out


def safety_change(group: pl.DataFrame, human: pl.DataFrame, rng: np.random.Generator,
                  draws: int = 2000) -> dict[str, float]:
    """Per SSM measure, the mean of (controller − human) over runs paired by intersection and seed,
    with a 95 % bootstrap interval over intersections (each with its seeds): ``conflicts_diff``,
    ``conflicts_diff_low``, ``conflicts_diff_high`` and the same for ``ttc_min_s`` and
    ``drac_max_mps2``. Nothing without the SSM device; a run without the measure (no conflict to
    time) is left out of that measure's pairs."""
    out: dict[str, float] = {}
    # Without the SSM device the runs hold 0 conflicts and NaN times: nothing was measured.
    if "ttc_min_s" not in human.columns or not human["ttc_min_s"].fill_nan(None).drop_nulls().len():
        return out
    for column in SAFETY:
        if column not in group.columns or column not in human.columns:
            continue
        pairs = (group.select("intersection", "seed", pl.col(column).fill_nan(None))
                 .join(human.select("intersection", "seed", pl.col(column).fill_nan(None).alias("human")),
                       on=["intersection", "seed"])
                 .drop_nulls())
        if not pairs.height:
            continue
        # Sorted, so that the same seed draws the same intervals (group_by's order is not fixed).
        per = (pairs.group_by("intersection").agg(diff=(pl.col(column) - pl.col("human")).sum(), n=pl.len())
               .sort("intersection"))
        diff, count = per["diff"].to_numpy(), per["n"].to_numpy()
        picks = rng.integers(0, len(diff), size=(draws, len(diff)))
        values = diff[picks].sum(axis=1) / count[picks].sum(axis=1)
        out.update({f"{column}_diff": float(diff.sum() / count.sum()),
                    f"{column}_diff_low": float(np.percentile(values, 2.5)),
                    f"{column}_diff_high": float(np.percentile(values, 97.5))})
    return out


def paired_differences(runs: pl.DataFrame, pairs: list[tuple[str, str]], seed: int = 0, draws: int = 4000) -> pl.DataFrame:
    """E(A) − E(B) in points for each ``(A, B)`` pair of controller specs, per suite and adoption level.

    Both are against the same ``human`` runs: with per-intersection sums over the seeds both ran,
    the difference is 100·(Σ B − Σ A) / Σ human, and its 95 % interval is a bootstrap over the
    intersections all three share (``draws`` resamples, one generator seeded ``seed`` per pair).
    """
    runs = with_adoption(runs)
    rows = []
    for suite in runs["suite"].unique().sort().to_list():
        mine = runs.filter(pl.col("suite") == suite)
        human = mine.filter(pl.col("controller") == "human")
        for a, b in pairs:
            levels = (set(mine.filter(pl.col("controller") == a)["adoption"].to_list())
                      & set(mine.filter(pl.col("controller") == b)["adoption"].to_list()))
            for level in sorted(levels):
                frames = [mine.filter((pl.col("controller") == name) & (pl.col("adoption") == level)) for name in (a, b)]
                # Only the seeds every one of the three ran, per intersection.
                common = (frames[0].select("intersection", "seed").join(frames[1].select("intersection", "seed"),
                                                                         on=["intersection", "seed"])
                          .join(human.select("intersection", "seed"), on=["intersection", "seed"]))
                sums = [frame.join(common, on=["intersection", "seed"]).group_by("intersection")
                        .agg(pl.col("co2_g_per_vehicle").sum()).sort("intersection") for frame in (*frames, human)]
                keys = sums[0]["intersection"].to_list()
                if not keys:
                    continue
                va, vb, vh = (frame["co2_g_per_vehicle"].to_numpy() for frame in sums)
                picks = np.random.default_rng(seed).integers(0, len(keys), size=(draws, len(keys)))
                values = 100.0 * (vb[picks].sum(axis=1) - va[picks].sum(axis=1)) / vh[picks].sum(axis=1)
                rows.append({"suite": suite, "adoption": level, "a": a, "b": b,
                             "difference_points": float(100.0 * (vb.sum() - va.sum()) / vh.sum()),
                             "low": float(np.percentile(values, 2.5)), "high": float(np.percentile(values, 97.5)),
                             "intersections": len(keys), "runs": int(common.height)})
    return pl.DataFrame(rows)


def choose(runs: pl.DataFrame, candidates: list[str], select_seeds: set[int] | None = None) -> pl.DataFrame:
    """The study's zero-shot choice per intersection, on one suite and adoption level's runs.

    Among ``candidates`` (and ``human``), the controller of lowest mean CO2 per vehicle over the seeds in
    ``select_seeds`` (all when ``None``) that passes the network constraints against the human runs on all
    seeds: throughput not lower and upstream wait not higher, by the paired rule of
    :func:`ecorust.assess.constraints.paired_tests` (a loss rejects when it exceeds its 95 % interval
    half-width and the practical tolerance; throughput is in veh/h here, so its one-vehicle floor is one
    veh/h, stricter than the assessment's). The constraints use every seed whatever ``select_seeds`` is, so
    that a choice on fewer seeds is not a more permissive test. Returns ``intersection``, ``chosen``.
    """
    from ecorust.assess.constraints import paired_tests

    pool = runs.filter(pl.col("controller").is_in(["human", *candidates]))
    metrics = pool.select(
        pl.col("intersection").alias("run_group"), "controller", pl.col("seed").alias("replicate"),
        pl.col("throughput_vph").alias("throughput_veh"), "upstream_wait_s")
    tests = paired_tests(metrics) if pool.filter(pl.col("controller") != "human").height else pl.DataFrame(
        schema={"run_group": pl.String, "controller": pl.String, "passes_throughput": pl.Boolean, "passes_wait": pl.Boolean})
    ranked = pool if select_seeds is None else pool.filter(pl.col("seed").is_in(sorted(select_seeds)))
    # A controller with no finite CO2 on the ranking seeds (failed runs) is never chosen.
    means = (ranked.group_by("intersection", "controller").agg(pl.col("co2_g_per_vehicle").fill_nan(None).mean().alias("g"))
             .filter(pl.col("g").is_not_null()))
    passing = tests.filter(pl.col("passes_throughput") & pl.col("passes_wait")).select(
        pl.col("run_group").alias("intersection"), "controller")
    allowed = pl.concat([passing, means.filter(pl.col("controller") == "human").select("intersection", "controller")])
    return (means.join(allowed, on=["intersection", "controller"]).sort("intersection", "g", "controller")
            .group_by("intersection", maintain_order=True).agg(pl.col("controller").first().alias("chosen")))


def chosen_runs(level_runs: pl.DataFrame, candidates: list[str], cross: bool) -> pl.DataFrame:
    """The runs of one suite and adoption level (with ``human``'s) that score the zero-shot choice: per
    intersection, the chosen controller's runs (:func:`choose`). In sample (``cross=False``) chosen on all the
    seeds it is scored on; with ``cross`` the seeds are split in two halves (even / odd), each scored with the
    choice ranked on the other half."""
    seeds = sorted(set(level_runs["seed"].to_list()))
    if cross:
        halves = [{s for s in seeds if s % 2 == 0}, {s for s in seeds if s % 2 == 1}]
        picks = [(choose(level_runs, candidates, halves[1 - k]), halves[k]) for k in (0, 1)]
    else:
        picks = [(choose(level_runs, candidates), set(seeds))]
    return pl.concat([level_runs.filter(pl.col("seed").is_in(sorted(scored_seeds)))
                      .join(choice, left_on=["intersection", "controller"], right_on=["intersection", "chosen"])
                      for choice, scored_seeds in picks])


def zero_shot(runs: pl.DataFrame, candidates: list[str], seed: int = 0, draws: int = 4000) -> pl.DataFrame:
    """E of the study's zero-shot choice (:func:`choose`) per suite and adoption level, 95 % bootstrap over
    intersections. ``e_pct``: chosen on the same seeds it is scored on (the study's in-sample choice);
    ``e_cross_pct``: seeds split in two halves (even / odd), each half scored with the controller ranked
    first on the other half, so no seed scores its own ranking (the constraints use all seeds). ``chosen``:
    how many intersections chose each controller (in sample)."""
    runs = with_adoption(runs)
    rows = []
    for suite in runs["suite"].unique().sort().to_list():
        mine = runs.filter(pl.col("suite") == suite)
        human = mine.filter(pl.col("controller") == "human")
        levels = sorted(set(mine.filter(pl.col("controller").is_in(candidates))["adoption"].drop_nulls().to_list()))
        for level in levels:
            level_runs = pl.concat([human, mine.filter(pl.col("controller").is_in(candidates) & (pl.col("adoption") == level))])
            chosen = choose(level_runs, candidates)
            scored = [(name, chosen_runs(level_runs, candidates, name == "cross")) for name in ("all", "cross")]
            row = {"suite": suite, "adoption": level, "candidates": ";".join(candidates)}
            for name, frame in scored:
                common = frame.select("intersection", "seed").join(human.select("intersection", "seed"), on=["intersection", "seed"])
                point, low, high = bootstrap_ratio(per_intersection(frame.join(common, on=["intersection", "seed"]), "co2_g_per_vehicle"),
                                                   per_intersection(human.join(common, on=["intersection", "seed"]), "co2_g_per_vehicle"),
                                                   np.random.default_rng(seed), draws)
                key = "e" if name == "all" else "e_cross"
                row.update({f"{key}_pct": point, f"{key}_low": low, f"{key}_high": high})
            counts = chosen.group_by("chosen").len()
            row["chosen"] = ", ".join(f"{name} {count}" for name, count in sorted(counts.iter_rows(), key=lambda r: -r[1]))
            rows.append(row)
    return pl.DataFrame(rows)


def summarise(runs: pl.DataFrame, ceilings: pl.DataFrame, seed: int = 12, optima: pl.DataFrame | None = None) -> pl.DataFrame:
    rng = np.random.default_rng(seed)
    # Streams of their own for the throughput and safety intervals, so E's intervals do not depend on them.
    traffic_rng = np.random.default_rng(seed + 1)
    safety_rng = np.random.default_rng(seed + 2)
    net_rng = np.random.default_rng(seed + 3)
    rows = []
    runs = with_adoption(runs)
    for suite in runs["suite"].unique().sort().to_list():
        mine = runs.filter(pl.col("suite") == suite)
        human = mine.filter(pl.col("controller") == "human")
        human_values = per_intersection(human, "co2_g_per_vehicle")
        rows.append({"suite": suite, "controller": "human", "adoption": None, "e_pct": 0.0, "low": None, "high": None,
                     "intersections": len(human_values), "runs": human.height,
                     "g_per_vehicle": float(human["co2_g_per_vehicle"].mean()), **traffic(human, human, traffic_rng)})
        for (controller, adoption), group in mine.filter(pl.col("controller") != "human").group_by("controller", "adoption", maintain_order=True):
            values = per_intersection(group, "co2_g_per_vehicle")
            point, low, high = bootstrap_ratio(values, human_values, rng)
            rows.append({"suite": suite, "controller": controller, "adoption": adoption, "e_pct": point, "low": low, "high": high,
                         "intersections": len(values), "runs": group.height, "g_per_vehicle": float(group["co2_g_per_vehicle"].mean()),
                         **traffic(group, human, traffic_rng), **safety_change(group, human, safety_rng),
                         **net_of_wait(group, human, net_rng)})
        if ceilings.height:
            ceiling = ceilings.filter(pl.col("suite") == suite)
            free = per_intersection(ceiling, "free_g_per_vehicle")
            point, low, high = bootstrap_ratio(free, per_intersection(ceiling, "signal_g_per_vehicle"), rng)
            rows.append({"suite": suite, "controller": "ceiling (held green)", "adoption": None, "e_pct": point, "low": low,
                         "high": high, "intersections": len(free), "runs": ceiling.height,
                         "g_per_vehicle": float(ceiling["free_g_per_vehicle"].mean())})
        if optima is not None and optima.height:
            # The per-vehicle optimum: Σ saved grams / Σ whole-traversal grams (ecorust.control.optimum),
            # bootstrap over intersections, as E.
            mine_optima = optima.filter(pl.col("suite") == suite)
            total = {key: part["human_total_g"].to_numpy() for (key,), part in mine_optima.group_by("intersection")}
            for label, column in (("per-vehicle optimum (DP)", "optimum_g"), ("per-vehicle optimum (best known)", "best_g")):
                after = {key: (part["human_total_g"] - part["human_g"] + part[column]).to_numpy()
                         for (key,), part in mine_optima.group_by("intersection")}
                point, low, high = bootstrap_ratio(after, total, rng)
                rows.append({"suite": suite, "controller": label, "adoption": None, "e_pct": point, "low": low, "high": high,
                             "intersections": len(total), "runs": int(mine_optima["seed"].n_unique()) * len(total),
                             "g_per_vehicle": None})
    return pl.DataFrame(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--intersections", default="0,4,8,12,16,20,24,28,32,36")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--horizon", type=int, default=600)
    parser.add_argument("--adoption", default="1.0,0.2")
    parser.add_argument("--controllers", default="glosa,anticipate",
                        help="comma-separated controller specs; separate them with `;` instead when a spec "
                             "has several settings (`plan:cooperative=1,slack=4;glosa`)")
    parser.add_argument("--idm", default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--suites", default=",".join(SUITES))
    parser.add_argument("--no-ceiling", action="store_true", help="skip the held-green runs")
    parser.add_argument("--hour", default="peak", choices=("peak", "off_peak"), help="demand hour (default peak)")
    parser.add_argument("--no-yield", action="store_true",
                        help="controlled vehicles do not yield to blocked lane changes (Scenario.yield_to_lane_changes; "
                             "reproduces runs before 2026-12-24)")
    parser.add_argument("--no-lift", action="store_true",
                        help="controlled vehicles keep their IDM acceleration limit (Scenario.lift_accel_limit; "
                             "reproduces runs before 2026-12-24, session 17)")
    parser.add_argument("--safety", action="store_true", help="run SUMO's SSM device (conflicts, TTC, DRAC)")
    parser.add_argument("--optimum", action="store_true",
                        help="also the per-vehicle optimum of every human run (ecorust.control.optimum) → optimum.parquet")
    parser.add_argument("--human-from", type=Path, default=None, metavar="DIR",
                        help="reuse the human runs of an earlier --out folder of the same hour, horizon, seeds and "
                             "suites instead of re-running them (not with the ceiling, --optimum or --safety)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--combine", default=None, metavar="DIR,DIR",
                        help="only summarise the runs.parquet/ceilings.parquet of earlier --out folders into --out "
                             "(a run found in several folders, e.g. the human baseline, is kept once if its copies agree)")
    parser.add_argument("--paired", default=None, metavar="A|B;C|D",
                        help="also E(A) − E(B) in points, paired by intersection and seed, with a 95 %% bootstrap "
                             "over intersections, for each `A|B` pair of controller specs → OUT/paired.csv")
    parser.add_argument("--select", default=None, metavar="A;B",
                        help="also E of the study's zero-shot choice per intersection among these controller specs "
                             "and human, under the throughput and upstream-wait constraints → OUT/selection.csv")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    candidates = [item.strip() for item in (args.select or "").split(";") if item.strip()]
    pairs = []
    for item in (args.paired or "").split(";"):
        if item.strip():
            a, bar, b = item.partition("|")
            if not bar or not a.strip() or not b.strip():
                parser.error(f"--paired: `{item}` is not `A|B`")
            pairs.append((a.strip(), b.strip()))
    if args.combine:
        folders = [Path(item) for item in args.combine.split(",")]
        runs = combined_runs(folders)
        held = [pl.read_parquet(folder / "ceilings.parquet") for folder in folders if (folder / "ceilings.parquet").exists()]
        ceilings = pl.concat(held) if held else pl.DataFrame()
        optima = [pl.read_parquet(folder / "optimum.parquet") for folder in folders if (folder / "optimum.parquet").exists()]
        report(runs, ceilings, args.out, runs["suite"][0], pl.concat(optima, how="diagonal_relaxed") if optima else None,
               pairs, candidates)
        return
    names = args.suites.split(",")
    suites = [load_suite(name) for name in names]
    human = None
    if args.human_from is not None:
        if not args.no_ceiling or args.optimum or args.safety:
            parser.error("--human-from needs --no-ceiling and no --optimum or --safety (they need the human results)")
        human = pl.read_parquet(args.human_from / "runs.parquet")
    seeds = list(range(args.seeds))
    all_runs, all_ceilings, all_optima = [], [], []
    started = time.time()
    for intersection in args.intersections.split(","):
        tick = time.time()
        runs, ceilings, optima = measure_intersection(
            intersection, seeds, args.horizon, [float(x) for x in args.adoption.split(",") if x],
            [c for c in args.controllers.split(";" if ";" in args.controllers else ",") if c], args.idm, args.workers, suites,
            ceiling=not args.no_ceiling, optimum=args.optimum, hour=args.hour, safety=args.safety,
            yield_to_lane_changes=not args.no_yield, lift_accel_limit=not args.no_lift, human=human,
        )
        if optima.height:
            all_optima.append(optima)
            pl.concat(all_optima, how="diagonal_relaxed").write_parquet(args.out / "optimum.parquet")
        all_runs.append(runs)
        if ceilings.height:
            all_ceilings.append(ceilings)
        pl.concat(all_runs, how="diagonal_relaxed").write_parquet(args.out / "runs.parquet")
        if all_ceilings:
            pl.concat(all_ceilings).write_parquet(args.out / "ceilings.parquet")
        print(f"intersection {intersection}: {time.time() - tick:.0f} s (total {time.time() - started:.0f} s)", flush=True)
    runs = pl.concat(all_runs, how="diagonal_relaxed")
    ceilings = pl.concat(all_ceilings) if all_ceilings else pl.DataFrame()
    report(runs, ceilings, args.out, names[0], pl.concat(all_optima, how="diagonal_relaxed") if all_optima else None,
           pairs, candidates)


def combined_runs(folders: list[Path]) -> pl.DataFrame:
    """The ``runs.parquet`` of several output folders as one table, one row per run × suite (:func:`unique_runs`)."""
    return unique_runs(pl.concat([pl.read_parquet(Path(folder) / "runs.parquet") for folder in folders], how="diagonal_relaxed"))


def unique_runs(runs: pl.DataFrame) -> pl.DataFrame:
    """One row per run × suite: a run measured in two of the combined folders (e.g. the ``human``
    baseline that every measurement repeats) is kept once when both copies agree on its CO2, and
    is an error when they do not (the folders were measured with different code or settings)."""
    key = ["controller", "scenario_key", "intersection", "seed", "suite"]
    if runs.is_empty() or not set(key) <= set(runs.columns):
        return runs
    spread = runs.group_by(key).agg(copies=pl.len(), values=pl.col("co2_g_per_vehicle").n_unique())
    differ = spread.filter(pl.col("values") > 1)
    if differ.height:
        first = differ.row(0, named=True)
        raise SystemExit(f"--combine: {differ.height} runs differ between the folders, e.g. {first['controller']} "
                         f"{first['scenario_key']} seed {first['seed']} ({first['suite']}): refusing to merge them")
    return runs.unique(subset=key, keep="first", maintain_order=True)


def report(runs: pl.DataFrame, ceilings: pl.DataFrame, out: Path, first_suite: str, optima: pl.DataFrame | None = None,
           pairs: list[tuple[str, str]] | None = None, candidates: list[str] | None = None) -> None:
    """Print and write the summary, the backlog counts, E without the flagged runs, the paired differences and
    the zero-shot choice."""
    summary = summarise(runs, ceilings, optima=optima)
    summary.write_csv(out / "summary.csv")
    flagged = runs.filter(pl.col("suite") == first_suite)
    print(f"runs flagged for insertion backlog (> 5 %): {int(flagged['backlog_flagged'].sum())} of {flagged.height}; "
          f"never inserted {int(flagged['vehicles_never_inserted'].sum())} of {int(flagged['vehicles_demanded'].sum())} demanded")
    # Sensitivity: intersection × seed pairs whose human run is flagged are dropped from every row.
    bad = runs.filter((pl.col("controller") == "human") & (pl.col("backlog_flagged") == 1.0)).select("intersection", "seed").unique()
    clean = runs.join(bad, on=["intersection", "seed"], how="anti")
    clean_ceilings = ceilings.join(bad, on=["intersection", "seed"], how="anti") if ceilings.height else ceilings
    clean_optima = (optima.with_columns(pl.col("seed").cast(pl.Int64)).join(
        bad.with_columns(pl.col("seed").cast(pl.Int64)), on=["intersection", "seed"], how="anti")
        if optima is not None and optima.height else optima)
    unflagged = summarise(clean, clean_ceilings, optima=clean_optima)
    unflagged.write_csv(out / "summary_unflagged.csv")
    with pl.Config(tbl_rows=100, tbl_cols=20):
        print(summary)
        print(f"without the {bad.height} intersection-seeds whose human run is flagged:")
        print(unflagged)
    if pairs:
        differences = paired_differences(runs, pairs)
        differences.write_csv(out / "paired.csv")
        for row in differences.iter_rows(named=True):
            print(f"{row['suite']} p={row['adoption']}: {row['a']} − {row['b']}: {row['difference_points']:+.2f} points "
                  f"[{row['low']:+.2f}, {row['high']:+.2f}] ({row['intersections']} intersections, {row['runs']} runs)")

    if candidates:
        selection = zero_shot(runs, candidates)
        selection.write_csv(out / "selection.csv")
        for row in selection.iter_rows(named=True):
            print(f"{row['suite']} p={row['adoption']}: zero-shot choice among {row['candidates']}, human: "
                  f"E {row['e_pct']:.2f} % [{row['e_low']:.2f}, {row['e_high']:.2f}], chosen on other seeds "
                  f"{row['e_cross_pct']:.2f} % [{row['e_cross_low']:.2f}, {row['e_cross_high']:.2f}] ({row['chosen']})")


if __name__ == "__main__":
    main()
