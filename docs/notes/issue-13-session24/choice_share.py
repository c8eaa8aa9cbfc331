"""Share of the zero-shot choice's 100 % benefit reached at lower adoption, paired bootstrap (issue 13, session 24).

The study's zero-shot choice (`scripts/measure_issue12.py`'s `choose` and `chosen_runs`: per intersection the candidate of lowest
mean CO2 per vehicle that passes the throughput and upstream-wait constraints against human, else human) is made
at each adoption level on its own runs. E = 1 − Σ CO2 per vehicle (chosen) / Σ (human) over the intersections'
sums over seeds, as `zero_shot`. The share E(level) / E(100 %) resamples the same intersections at both levels
(4,000 resamples, seed 0). `in sample`: chosen on the seeds it is scored on (the study's choice); `cross`: seeds
split into even and odd halves, each scored with the choice ranked on the other half.

    .venv/bin/python docs/notes/issue-13-session24/choice_share.py --combine FOLDER,FOLDER,... \
        --select "plan;plan:safe_follow=2;plan:suite=study" --levels 0.2,0.1
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import polars as pl

ROOT = Path(__file__).resolve().parents[3]
spec = importlib.util.spec_from_file_location("measure_issue12", ROOT / "scripts" / "measure_issue12.py")
measure = importlib.util.module_from_spec(spec)
sys.modules["measure_issue12"] = measure
spec.loader.exec_module(measure)


def chosen_sums(runs: pl.DataFrame, human: pl.DataFrame, candidates: list[str], level: float, cross: bool) -> pl.DataFrame:
    """Per intersection: Σ over seeds of the chosen controller's and of human's CO2 per vehicle."""
    level_runs = pl.concat([human, runs.filter(pl.col("controller").is_in(candidates) & (pl.col("adoption") == level))])
    frame = measure.chosen_runs(level_runs, candidates, cross)
    frame = frame.join(human.select("intersection", "seed", pl.col("co2_g_per_vehicle").alias("h")), on=["intersection", "seed"])
    return frame.group_by("intersection").agg(pl.col("co2_g_per_vehicle").sum().alias("c"), pl.col("h").sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--combine", required=True)
    parser.add_argument("--select", required=True)
    parser.add_argument("--levels", default="0.2,0.1")
    parser.add_argument("--suites", default="neuralmoves,study")
    args = parser.parse_args()
    folders = [Path(item) for item in args.combine.split(",")]
    runs = measure.with_adoption(measure.combined_runs(folders))
    # Failed runs (no CO2) are left out; `choose` never picks them either.
    runs = runs.filter(~pl.col("failed").fill_null(False))
    candidates = [c.strip() for c in args.select.split(";") if c.strip()]
    for suite in args.suites.split(","):
        mine = runs.filter(pl.col("suite") == suite)
        human = mine.filter(pl.col("controller") == "human")
        for cross in (False, True):
            top = chosen_sums(mine, human, candidates, 1.0, cross)
            for level in [float(x) for x in args.levels.split(",")]:
                low = chosen_sums(mine, human, candidates, level, cross)
                j = top.join(low, on="intersection", suffix="_low").sort("intersection")
                c, h, cl, hl = (j[k].to_numpy() for k in ("c", "h", "c_low", "h_low"))
                e_top, e_low = 1 - c.sum() / h.sum(), 1 - cl.sum() / hl.sum()
                idx = np.random.default_rng(0).integers(0, j.height, (4000, j.height))
                ratio = (1 - cl[idx].sum(1) / hl[idx].sum(1)) / (1 - c[idx].sum(1) / h[idx].sum(1))
                print(f"{suite:12s} {'cross' if cross else 'in sample':9s} E(1) {100 * e_top:6.2f} %  E({level:g}) "
                      f"{100 * e_low:5.2f} %  share {100 * e_low / e_top:5.1f} % [{100 * np.percentile(ratio, 2.5):.1f}, "
                      f"{100 * np.percentile(ratio, 97.5):.1f}]  (n={j.height})")


if __name__ == "__main__":
    main()
