"""Severe conflicts of the zero-shot choices at 10 % and 100 %, on the SSM seeds the safety constraint saw and on held-out ones
(issue 13, session 26).

For each choice (a `chosen.csv`: suite, adoption, intersection, chosen — session 25's unconstrained choice and
`safe_choice.py`'s constrained ones) and for the default alone (`plan` everywhere), per intersection the distinct
conflicts (`safe_choice.distinct`) with minimum TTC < 0.5 s and with maximum DRAC > 3 m/s² per run of the chosen
controller minus human's on the same seeds; mean over the 40 intersections with a 95 % bootstrap (4,000 draws,
seed 0). `--seeds in` reads the SSM runs of seeds 0–1 (those `safe_choice.py` chose on), `--seeds out` those of
seeds 2–3 (`ssm_*_s23/`, run for this check); `--level` 0.1 or 1. `--changes`: only the intersections where the
binomial constraint changed the choice (at 100 % the held-out runs cover only those).

    .venv/bin/python docs/notes/issue-13-session26/heldout.py --seeds out --level 0.1
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import polars as pl

ROOT = Path(__file__).resolve().parents[3]
HERE = Path(__file__).resolve().parent
spec = importlib.util.spec_from_file_location("safe_choice", HERE / "safe_choice.py")
safe = importlib.util.module_from_spec(spec)
sys.modules["safe_choice"] = safe
spec.loader.exec_module(safe)

N22, N23, N24, N25 = (ROOT / "docs/notes" / f"issue-13-session{n}" for n in (22, 23, 24, 25))
#: SSM folders by (seeds, level) and controller: seeds 0–1 (sessions 22–25, what `safe_choice.py` chose on) and
#: held-out seeds 2–3 (this session). Human driving does not depend on the level.
FOLDERS = {
    ("in", 0.1): {"human": [Path("/tmp/ssm_human")], "plan": [N24 / "ssm_p0.1"],
                  "plan:suite=study": [N25 / "ssm_study_p0.1"]},
    ("in", 1.0): {"human": [Path("/tmp/ssm_human")], "plan:safe_follow=2": [N22 / "ssm_sf"],
                  "plan:suite=study": [N23 / "ssm_study", N25 / "ssm_study_b"]},
    ("out", 0.1): {"human": [HERE / "ssm_human_s23"], "plan": [HERE / "ssm_plan_p0.1_s23"],
                   "plan:suite=study": [HERE / "ssm_study_p0.1_s23"]},
    ("out", 1.0): {"human": [HERE / "ssm_human_s23"], "plan:safe_follow=2": [HERE / "ssm_sf_p1_s23"],
                   "plan:suite=study": [HERE / "ssm_study_p1_s23"]},
}
DEFAULT = {0.1: "plan", 1.0: "plan:safe_follow=2"}
CHOICES = {"unconstrained (session 25)": ROOT / "docs/notes/issue-13-session25/choice_chosen.csv",
           "safe, binomial": HERE / "safe_binomial" / "chosen.csv", "safe, strict": HERE / "safe_strict" / "chosen.csv"}


def per_run(folders: list[Path], intersection: str, human: bool) -> tuple[float, float, int]:
    """Distinct conflicts with TTC < 0.5 s and with DRAC > 3 m/s² per run, and the runs, at one intersection."""
    keep = (pl.col("controller") == "human") if human else (pl.col("controller") != "human")
    row = safe.tail_counts(folders, [intersection], keep).row(0, named=True)
    return row["ttc05"] / row["runs"], row["drac3"] / row["runs"], row["runs"]


def changes(counts, level: float) -> None:
    """Per suite, the intersections where the binomial safety constraint changed the choice: the distinct severe
    conflicts per run of human, of the unconstrained choice and of the constrained one, and their totals."""
    def load(path: Path) -> dict[tuple[str, str], str]:
        frame = pl.read_csv(path, schema_overrides={"intersection": pl.String}).filter(pl.col("adoption") == level)
        return {(s, i): c for s, i, c in frame.select("suite", "intersection", "chosen").iter_rows()}

    before, after = load(CHOICES["unconstrained (session 25)"]), load(CHOICES["safe, binomial"])
    for suite in sorted({s for s, _ in before}):
        moved = sorted((i for (s, i) in before if s == suite and before[(s, i)] != after[(s, i)]), key=int)
        totals = np.zeros((3, 2))
        print(f"{suite}, {len(moved)} intersections changed (per run: TTC < 0.5 s / DRAC > 3 m/s²):")
        for i in moved:
            row = [counts(c, i)[:2] for c in ("human", before[(suite, i)], after[(suite, i)])]
            totals += np.array(row)
            print(f"  SLC {i:>2}: human {row[0][0]:.1f} / {row[0][1]:.1f}; {before[(suite, i)]} {row[1][0]:.1f} / "
                  f"{row[1][1]:.1f} → {after[(suite, i)]} {row[2][0]:.1f} / {row[2][1]:.1f}")
        print(f"  total: human {totals[0, 0]:.1f} / {totals[0, 1]:.1f}; unconstrained {totals[1, 0]:.1f} / "
              f"{totals[1, 1]:.1f}; constrained {totals[2, 0]:.1f} / {totals[2, 1]:.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", choices=("in", "out"), required=True)
    parser.add_argument("--level", type=float, default=0.1)
    parser.add_argument("--changes", action="store_true",
                        help="only where the binomial constraint changed the choice: both controllers, per intersection")
    args = parser.parse_args()
    folders = FOLDERS[(args.seeds, args.level)]
    intersections = [str(i) for i in range(40)]
    cache: dict[tuple[str, str], tuple[float, float, int]] = {}

    def counts(controller: str, intersection: str) -> tuple[float, float, int]:
        if (controller, intersection) not in cache:
            cache[(controller, intersection)] = per_run(folders[controller], intersection, controller == "human")
        return cache[(controller, intersection)]

    if args.changes:
        changes(counts, args.level)
        return
    human = np.array([counts("human", i)[:2] for i in intersections])
    print(f"SSM seeds {'0–1' if args.seeds == 'in' else '2–3'}, adoption {args.level:g}, 40 intersections; human per run: "
          f"TTC < 0.5 s {human[:, 0].mean():.2f}, DRAC > 3 m/s² {human[:, 1].mean():.2f} (distinct conflicts)")
    choices = {f"default alone (`{DEFAULT[args.level]}`)": {("all", i): DEFAULT[args.level] for i in intersections}}
    for label, path in CHOICES.items():
        frame = pl.read_csv(path, schema_overrides={"intersection": pl.String}).filter(pl.col("adoption") == args.level)
        choices[label] = {(s, i): c for s, i, c in frame.select("suite", "intersection", "chosen").iter_rows()}
    rng = np.random.default_rng(0)
    draws = rng.integers(0, len(intersections), (4000, len(intersections)))
    for label, choice in choices.items():
        for suite in sorted({s for s, _ in choice}):
            chosen = [choice[(suite, i)] for i in intersections]
            mine = np.array([counts(c, i)[:2] for c, i in zip(chosen, intersections)])
            diff = mine - human
            cells = []
            for k, name in enumerate(("TTC < 0.5 s", "DRAC > 3 m/s²")):
                boot = diff[:, k][draws].mean(1)
                cells.append(f"{name} {diff[:, k].mean():+.2f} [{np.percentile(boot, 2.5):+.2f}, {np.percentile(boot, 97.5):+.2f}]")
            mix = ", ".join(f"{c} {chosen.count(c)}" for c in sorted(set(chosen)))
            print(f"{label:38s} {suite:11s} " + "; ".join(cells) + f"  ({mix})")


if __name__ == "__main__":
    main()
