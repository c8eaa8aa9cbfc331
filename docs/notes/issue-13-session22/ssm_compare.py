"""Compare the conflicts of `ssm_conflicts.py` against human driving (issue 13, session 22).

Per controller, paired with human by intersection and seed, 95 % bootstrap over intersections (2,000 draws, seed 0):

1. conflicts per run with minimum TTC below t (t = 0.5 … 3 s), controller − human;
2. the mean minimum TTC (of the TTCs within the device's 3-s threshold, as `ttc_min_s`) over all conflicts, and
   over the conflicts on the modeled approach,
   junction and exit only (where the controller acts) and upstream of them (feeder and ghost, null segment);
3. matched conflicts: (intersection, seed, ego, foe) present under both; the mean paired difference of minimum TTC;
   and the mean minimum TTC of the conflicts that human driving has and the controller does not (removed) and of
   those the controller has and human driving does not (new).

    .venv/bin/python docs/notes/issue-13-session22/ssm_compare.py [FOLDER ...]

(several folders are joined: e.g. the human runs of `ssm/` and a controller's runs in another folder).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import polars as pl

HERE = Path(__file__).resolve().parent
THRESHOLDS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
DRAWS = 2000


def boot(per_intersection: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    """Mean over intersections and its 95 % percentile bootstrap interval."""
    values = per_intersection[np.isfinite(per_intersection)]
    draws = rng.integers(0, len(values), size=(DRAWS, len(values)))
    means = values[draws].mean(axis=1)
    return float(values.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def fmt(triple: tuple[float, float, float], digits: int = 3) -> str:
    mean, low, high = triple
    return f"{mean:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"


def main() -> None:
    folders = [Path(item) for item in sys.argv[1:]] or [HERE / "ssm"]
    conflicts = pl.concat([pl.read_parquet(path) for folder in folders for path in sorted(folder.glob("conflicts_*.parquet"))],
                          how="diagonal_relaxed")
    conflicts = conflicts.with_columns(
        pl.col("ttc_s").fill_nan(None),
        place=pl.when(pl.col("ego_segment").is_null()).then(pl.lit("upstream")).otherwise(pl.lit("modeled")))
    runs = pl.concat([pl.read_parquet(path) for folder in folders for path in sorted(folder.glob("runs_*.parquet"))])
    keys = ["intersection", "seed"]
    print(f"{runs['intersection'].n_unique()} intersections, seeds {sorted(runs['seed'].unique().to_list())}; "
          f"conflicts per run (mean): " + ", ".join(
              f"{c} {runs.filter(pl.col('controller') == c)['conflicts'].mean():.0f}" for c in runs["controller"].unique(maintain_order=True)))
    human = conflicts.filter(pl.col("controller") == "human")
    for controller in [c for c in runs["controller"].unique(maintain_order=True).to_list() if c != "human"]:
        rng = np.random.default_rng(0)
        mine = conflicts.filter(pl.col("controller") == controller)
        # The (intersection, seed) runs both have (a run without conflicts counts 0).
        both_keys = (runs.filter(pl.col("controller") == "human").select(keys)
                     .join(runs.filter(pl.col("controller") == controller).select(keys), on=keys))
        print(f"\n## {controller} − human")
        # 1. Counting distribution.
        print("conflicts per run with minimum TTC below t (human count; difference [95 %]):")
        for t in THRESHOLDS:
            def count(frame: pl.DataFrame) -> pl.DataFrame:
                return frame.filter(pl.col("ttc_s") < t).group_by(keys).len().with_columns(pl.col("len").cast(pl.Int64))
            paired = (both_keys
                      .join(count(human), on=keys, how="left").rename({"len": "h"})
                      .join(count(mine), on=keys, how="left").rename({"len": "c"}).fill_null(0))
            per = paired.group_by("intersection").agg((pl.col("c") - pl.col("h")).mean().alias("d"), pl.col("h").mean())
            share = f"{paired['c'].sum() / paired['h'].sum() - 1:+.0%}" if paired["h"].sum() else "n/a"
            print(f"  t < {t:.1f} s: human {per['h'].mean():7.1f}  {fmt(boot(per['d'].to_numpy().astype(float), rng), 1)}"
                  f"  ({share})")
        print("conflicts per run with maximum DRAC above d (harsh braking):")
        for d in (3.0, 4.0, 6.0):
            def harsh(frame: pl.DataFrame) -> pl.DataFrame:
                return (frame.filter(pl.col("drac_mps2").fill_nan(None) > d).group_by(keys).len()
                        .with_columns(pl.col("len").cast(pl.Int64)))
            paired = (both_keys
                      .join(harsh(human), on=keys, how="left").rename({"len": "h"})
                      .join(harsh(mine), on=keys, how="left").rename({"len": "c"}).fill_null(0))
            per = paired.group_by("intersection").agg((pl.col("c") - pl.col("h")).mean().alias("d"), pl.col("h").mean())
            print(f"  DRAC > {d:.0f} m/s²: human {per['h'].mean():6.1f}  {fmt(boot(per['d'].to_numpy().astype(float), rng), 1)}"
                  f"  ({controller} {paired['c'].mean():.1f})")
        close = mine.filter(pl.col("ttc_s") < 0.5).group_by("place", "ego_controlled").len().sort("len", descending=True)
        print("  conflicts with TTC < 0.5 s by where the ego was: " + "; ".join(
            f"{row['place']}, controlled={row['ego_controlled']}: {row['len']}" for row in close.iter_rows(named=True)))
        # 2. Mean minimum TTC, all and by place.
        for place in ("all", "modeled", "upstream"):
            def mean_ttc(frame: pl.DataFrame) -> pl.DataFrame:
                chosen = frame if place == "all" else frame.filter(pl.col("place") == place)
                # Only TTCs within the device's 3-s threshold, as `ecorust.sumo.metrics.mean_conflict_ttc`.
                chosen = chosen.filter(pl.col("ttc_s") <= 3.0)
                return chosen.group_by(keys).agg(pl.col("ttc_s").mean(), pl.len().cast(pl.Int64).alias("n"))
            paired = mean_ttc(human).join(mean_ttc(mine), on=keys, suffix="_c")
            per = paired.group_by("intersection").agg((pl.col("ttc_s_c") - pl.col("ttc_s")).mean().alias("d"),
                                                      pl.col("n").sum().alias("nh"), pl.col("n_c").sum().alias("nc"))
            print(f"mean minimum TTC, {place:8s} conflicts (human {paired['n'].sum():6d}, {controller} "
                  f"{paired['n_c'].sum():6d}): {fmt(boot(per['d'].to_numpy().astype(float), rng))} s")
        # 3. Matched conflicts.
        pair = keys + ["ego", "foe"]
        first = lambda frame: frame.sort("begin").unique(pair, keep="first", maintain_order=True)  # noqa: E731
        within = lambda frame: frame.filter(pl.col("ttc_s") <= 3.0)  # noqa: E731
        matched = within(first(human)).join(within(first(mine)), on=pair, suffix="_c")
        per = matched.group_by("intersection").agg((pl.col("ttc_s_c") - pl.col("ttc_s")).mean().alias("d"))
        removed = within(first(human)).join(first(mine), on=pair, how="anti")
        new = within(first(mine)).join(first(human), on=pair, how="anti")
        print(f"matched (same ego, foe, intersection, seed): {matched.height} pairs; minimum TTC {controller} − human "
              f"{fmt(boot(per['d'].to_numpy().astype(float), rng))} s (human mean {matched['ttc_s'].mean():.3f} s)")
        print(f"  human-only conflicts: {removed.height}, mean minimum TTC {removed['ttc_s'].mean():.3f} s; "
              f"{controller}-only: {new.height}, mean {new['ttc_s'].mean():.3f} s")
        modeled = mine.filter(pl.col("place") == "modeled")
        by = modeled.group_by("ego_controlled").agg(pl.len(), pl.col("ttc_s").mean()).sort("ego_controlled")
        print("  on the modeled segments by ego control: " + "; ".join(
            f"controlled={row['ego_controlled']}: {row['len']} conflicts, mean TTC {row['ttc_s']:.3f} s" for row in by.iter_rows(named=True)))


if __name__ == "__main__":
    main()
