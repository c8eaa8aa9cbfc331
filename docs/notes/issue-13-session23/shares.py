"""Share of the 100 % benefit reached at lower adoption, with a paired 95 % bootstrap (issue 13, session 23).

Each argument is ``LABEL=FOLDER:CONTROLLER`` for the 100 % runs and ``FOLDER:CONTROLLER`` for the lower levels
(``--low``); E = 1 − Σ CO2 per vehicle (controller) / Σ (human) over the intersections' means over the seeds (as
``../issue-13-session17/compare.py``); the share E(level) / E(100 %) resamples the same intersections at both
levels (4,000 resamples, seed 0). Example (today's default `plan`, session 22's 100 % runs):

    .venv/bin/python docs/notes/issue-13-session23/shares.py \\
        --top "plan=docs/notes/issue-13-session22/sf_peak:plan:safe_follow=2" \\
        --low "docs/notes/issue-13-session23/plan_peak_partial:plan" --levels 0.2,0.1
"""
from __future__ import annotations

import argparse

import numpy as np
import polars as pl


def means(folder: str, controller: str, level: str, seeds: int) -> pl.DataFrame:
    """Per suite and intersection: the controller's and human's CO2 per vehicle, averaged over the seeds."""
    runs = pl.read_parquet(f"{folder}/runs.parquet").filter(~pl.col("failed").fill_null(False)
                                                            & (pl.col("seed") < seeds))
    mine = runs.filter((pl.col("controller") == controller) & pl.col("scenario_key").str.ends_with(f"/p{level}"))
    human = runs.filter(pl.col("controller") == "human")
    if not mine.height:
        raise SystemExit(f"no runs of `{controller}` at p{level} in {folder}")

    def agg(frame: pl.DataFrame, name: str) -> pl.DataFrame:
        return frame.group_by("suite", "intersection").agg(pl.col("co2_g_per_vehicle").mean().alias(name))
    return agg(mine, "c").join(agg(human, "h"), on=["suite", "intersection"]).sort("suite", "intersection")


def split(argument: str) -> tuple[str, str]:
    folder, _, controller = argument.partition(":")
    return folder, controller


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", required=True, help="LABEL=FOLDER:CONTROLLER of the 100 %% runs")
    parser.add_argument("--low", required=True, help="FOLDER:CONTROLLER of the lower-adoption runs")
    parser.add_argument("--levels", default="0.2,0.1")
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    label, _, top_spec = args.top.partition("=")
    rng = np.random.default_rng(0)
    top = means(*split(top_spec), "1", args.seeds)
    for level in args.levels.split(","):
        low = means(*split(args.low), level, args.seeds).rename({"c": "low", "h": "h_low"})
        both = top.join(low, on=["suite", "intersection"])
        for suite in both["suite"].unique().sort():
            g = both.filter(pl.col("suite") == suite)
            h, c, lo = g["h"].to_numpy(), g["c"].to_numpy(), g["low"].to_numpy()
            idx = rng.integers(0, g.height, (4000, g.height))
            e_top, e_low = 100 * (1 - c.sum() / h.sum()), 100 * (1 - lo.sum() / h.sum())
            share = 100 * (h.sum() - lo.sum()) / (h.sum() - c.sum())
            boot = 100 * (h[idx].sum(1) - lo[idx].sum(1)) / (h[idx].sum(1) - c[idx].sum(1))
            print(f"{label:28s} {suite:12s} E(1) {e_top:5.2f} %  E({level}) {e_low:5.2f} %  share {share:5.1f} % "
                  f"[{np.percentile(boot, 2.5):.1f}, {np.percentile(boot, 97.5):.1f}]  (n={g.height})")


if __name__ == "__main__":
    main()
