"""The study's zero-shot choice with a safety constraint (issue 13, session 26).

Session 25 found the zero-shot choice at 10 % adoption worse than human driving in conflicts under 0.5 s of TTC
(+1.5 [+0.1, +2.8] per run neuralmoves-scored, +2.1 [+0.7, +3.5] `study`-scored), though every candidate passes the
study's three network constraints. This script adds a fourth, per intersection: a candidate is **unsafe** there when,
over the SSM seeds (0–1, SUMO's SSM device, `../issue-13-session22/ssm_conflicts.py`), it has more conflicts with
minimum TTC < 0.5 s, or more with maximum DRAC > 3 m/s², than human driving on the same seeds — any excess
(`--rule strict`) or an excess beyond chance (`--rule binomial`, the default: an exact one-sided test, p < 0.05). Unsafe candidates
are dropped before `scripts/measure_issue12.py`'s `choose` (lowest mean CO2 over 5 seeds among those passing the
throughput and upstream-wait constraints, else human). It prints, per suite and level, how many (intersection,
candidate) pairs the constraint removes, what is chosen, E of the choice (in sample and cross-seed) and its share of
the 100 % benefit (`../issue-13-session24/choice_share.py`'s paired bootstrap), with and without the constraint,
and writes the constrained choice to `OUT/chosen.csv` (`../issue-13-session25/choice_ssm.py --chosen` assembles
its SSM runs; the honest check is on SSM seeds the constraint did not see).

    .venv/bin/python docs/notes/issue-13-session26/safe_choice.py --rule binomial --out docs/notes/issue-13-session26/safe_binomial
"""
from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import polars as pl

ROOT = Path(__file__).resolve().parents[3]
NOTES = ROOT / "docs" / "notes"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


measure = _load("measure_issue12", ROOT / "scripts" / "measure_issue12.py")
share = _load("choice_share", NOTES / "issue-13-session24" / "choice_share.py")
choice_ssm = _load("choice_ssm", NOTES / "issue-13-session25" / "choice_ssm.py")


def distinct(conflicts: pl.DataFrame) -> int:
    """Distinct conflicts: SUMO's SSM output holds each conflict twice, once with each vehicle as the ego (the
    counts of sessions 21–25 are of these records, twice the distinct conflicts), so a count test is on distinct
    (run, unordered vehicle pair) — a pair in conflict more than once in a run counts once."""
    return conflicts.select("seed", a=pl.min_horizontal("ego", "foe"), b=pl.max_horizontal("ego", "foe")).unique().height


def tail_counts(folders: list[Path], intersections: list[str], keep) -> pl.DataFrame:
    """Per intersection: distinct conflicts (:func:`distinct`) with TTC < 0.5 s and with DRAC > 3 m/s² summed over
    the SSM runs (seeds) of the rows ``keep`` selects, and the number of runs."""
    rows = []
    for intersection in intersections:
        runs = choice_ssm.read(folders, "runs", intersection)
        conflicts = choice_ssm.read(folders, "conflicts", intersection)
        runs = runs.filter(keep) if runs.height else runs
        if not runs.height:
            continue
        conflicts = conflicts.filter(keep) if conflicts.height else conflicts
        ttc = distinct(conflicts.filter(pl.col("ttc_s").fill_nan(None) < 0.5)) if conflicts.height else 0
        drac = distinct(conflicts.filter(pl.col("drac_mps2").fill_nan(None) > 3.0)) if conflicts.height else 0
        rows.append({"intersection": intersection, "ttc05": ttc, "drac3": drac, "runs": runs.height})
    return pl.DataFrame(rows, schema={"intersection": pl.String, "ttc05": pl.Int64, "drac3": pl.Int64, "runs": pl.Int64})


def worse(count: int, human: int, rule: str) -> bool:
    """Is a candidate's count of tail conflicts worse than human's on the same runs? ``strict``: any excess.
    ``binomial``: beyond chance — the one-sided exact test that, given the n = count + human conflicts of both, as
    many or more fall to the candidate when both rates are equal (Binomial(n, ½)), p < 0.05."""
    if count <= human:
        return False
    if rule == "strict":
        return True
    n = count + human
    return sum(math.comb(n, k) for k in range(count, n + 1)) / 2**n < 0.05


def unsafe_pairs(sources: dict[tuple[float, str], list[Path]], human: Path, intersections: list[str],
                 rule: str) -> pl.DataFrame:
    """(adoption, intersection, controller) where the candidate's SSM tail is worse than human's (:func:`worse`)
    on the same seeds."""
    base = tail_counts([human], intersections, pl.col("controller") == "human")
    rows = []
    for (level, candidate), folders in sorted(sources.items()):
        mine = tail_counts(folders, intersections, pl.col("controller") != "human")
        both = mine.join(base, on="intersection", suffix="_h")
        bad = both.filter((pl.col("runs") != pl.col("runs_h")))
        if bad.height:
            raise SystemExit(f"{candidate} at {level:g}: SSM runs differ from human's at {bad['intersection'].to_list()}")
        missing = sorted(set(intersections) - set(both["intersection"].to_list()))
        if missing:
            raise SystemExit(f"{candidate} at {level:g}: no SSM runs at intersections {missing} in {folders}")
        for row in both.iter_rows(named=True):
            if worse(row["ttc05"], row["ttc05_h"], rule) or worse(row["drac3"], row["drac3_h"], rule):
                rows.append({"adoption": level, "intersection": row["intersection"], "controller": candidate,
                             "ttc05": row["ttc05"], "ttc05_h": row["ttc05_h"], "drac3": row["drac3"],
                             "drac3_h": row["drac3_h"]})
    return pl.DataFrame(rows, schema={"adoption": pl.Float64, "intersection": pl.String, "controller": pl.String,
                                      "ttc05": pl.Int64, "ttc05_h": pl.Int64, "drac3": pl.Int64, "drac3_h": pl.Int64})


def share_line(mine: pl.DataFrame, human: pl.DataFrame, candidates: list[str], level: float, cross: bool,
               reference: pl.DataFrame | None = None) -> str:
    """E at 100 % and at ``level`` and the share, 95 % bootstrap over intersections (4,000 draws, seed 0, the same
    intersections at both levels); with ``reference`` (another choice's runs) also E(``level``) over *its* 100 % E."""
    top = share.chosen_sums(mine, human, candidates, 1.0, cross)
    low = share.chosen_sums(mine, human, candidates, level, cross)
    j = top.join(low, on="intersection", suffix="_low").sort("intersection")
    if reference is not None:
        ref_human = reference.filter(pl.col("controller") == "human")
        j = j.join(share.chosen_sums(reference, ref_human, candidates, 1.0, cross), on="intersection", suffix="_ref").sort("intersection")
    c, h, cl, hl = (j[k].to_numpy() for k in ("c", "h", "c_low", "h_low"))
    idx = np.random.default_rng(0).integers(0, j.height, (4000, j.height))
    e_top, e_low = 1 - c.sum() / h.sum(), 1 - cl.sum() / hl.sum()
    e_top_draws = 1 - c[idx].sum(1) / h[idx].sum(1)
    e_low_draws = 1 - cl[idx].sum(1) / hl[idx].sum(1)
    ratio = e_low_draws / e_top_draws
    line = (f"E(1) {100 * e_top:5.2f} % [{100 * np.percentile(e_top_draws, 2.5):.2f}, {100 * np.percentile(e_top_draws, 97.5):.2f}]"
            f"  E({level:g}) {100 * e_low:5.2f} % [{100 * np.percentile(e_low_draws, 2.5):.2f}, "
            f"{100 * np.percentile(e_low_draws, 97.5):.2f}]  share {100 * e_low / e_top:5.1f} % "
            f"[{100 * np.percentile(ratio, 2.5):.1f}, {100 * np.percentile(ratio, 97.5):.1f}]")
    if reference is not None:
        cr, hr = j["c_ref"].to_numpy(), j["h_ref"].to_numpy()
        e_ref = 1 - cr.sum() / hr.sum()
        over_ref = e_low_draws / (1 - cr[idx].sum(1) / hr[idx].sum(1))
        line += (f"  of the unconstrained E(1) {100 * e_low / e_ref:5.1f} % [{100 * np.percentile(over_ref, 2.5):.1f}, "
                 f"{100 * np.percentile(over_ref, 97.5):.1f}]")
    return line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--combine", default=choice_ssm.COMBINE)
    parser.add_argument("--select", default="plan;plan:safe_follow=2;plan:suite=study")
    parser.add_argument("--folders", default=choice_ssm.FOLDERS,
                        help="SSM runs of the candidates: LEVEL|CANDIDATE=FOLDER[+FOLDER];...")
    parser.add_argument("--human", type=Path, default=Path("/tmp/ssm_human"))
    parser.add_argument("--suites", default="neuralmoves,study")
    parser.add_argument("--rule", choices=("strict", "binomial"), default="binomial",
                        help="when a candidate's tail count is worse than human's (see `worse`)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    runs, candidates, sources = choice_ssm.inputs(args.combine, args.select, args.folders)
    levels = sorted({lv for lv, _ in sources}, reverse=True)
    intersections = sorted({str(i) for i in runs["intersection"].unique().to_list()}, key=int)
    unsafe = unsafe_pairs(sources, args.human, intersections, args.rule)
    args.out.mkdir(parents=True, exist_ok=True)
    unsafe.write_csv(args.out / "unsafe.csv")
    # A candidate without SSM runs at a level cannot be judged there: it is not offered at that level.
    judged = {(lv, c) for lv, c in sources}
    key = pl.col("intersection").cast(pl.String)
    drop = unsafe.select("adoption", "intersection", "controller")
    safe_runs = (runs.with_columns(key.alias("_i"))
                 .join(drop.rename({"intersection": "_i"}), on=["adoption", "_i", "controller"], how="anti")
                 .filter((pl.col("controller") == "human") | pl.struct("adoption", "controller").map_elements(
                     lambda s: (s["adoption"], s["controller"]) in judged, return_dtype=pl.Boolean))
                 .drop("_i"))
    chosen_rows = []
    for suite in args.suites.split(","):
        for label, frame in (("unconstrained", runs), ("safe", safe_runs)):
            mine = frame.filter(pl.col("suite") == suite)
            human = mine.filter(pl.col("controller") == "human")
            for level in levels:
                level_runs = pl.concat([human, mine.filter(pl.col("controller").is_in(candidates)
                                                           & (pl.col("adoption") == level))])
                choice = measure.choose(level_runs, candidates).sort("intersection")
                counts = ", ".join(f"{c} {n}" for c, n in choice.group_by("chosen").len().sort("chosen").iter_rows())
                print(f"{suite:11s} {label:13s} {level:4g}: {counts}")
                if label == "safe":
                    chosen_rows += [{"suite": suite, "adoption": level, "intersection": str(i), "chosen": c}
                                    for i, c in choice.iter_rows()]
            for level in [lv for lv in levels if lv < 1.0]:
                for cross in (False, True):
                    reference = runs.filter(pl.col("suite") == suite) if label == "safe" else None
                    print(f"{suite:11s} {label:13s} {'cross' if cross else 'in sample':9s} "
                          + share_line(mine, human, candidates, level, cross, reference))
    pl.DataFrame(chosen_rows).write_csv(args.out / "chosen.csv")
    print("unsafe (level, candidate): " + ", ".join(f"{lv:g} {c} {n}" for lv, c, n in
          unsafe.group_by("adoption", "controller").len().sort("adoption", "controller").iter_rows()))


if __name__ == "__main__":
    main()
