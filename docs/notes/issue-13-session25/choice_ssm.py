"""SSM of the study's zero-shot choice itself: per intersection, the conflicts of the controller it chose (issue 13, session 25).

The choice (`scripts/measure_issue12.py`'s `choose`: per intersection the candidate of lowest mean CO2 per vehicle
over 5 seeds that passes the throughput and upstream-wait constraints against human, else human) is made per
scoring suite and adoption level on the runs of `--combine`. For each (suite, level) this script assembles a folder
of SSM conflicts in which intersection i holds the SSM runs (seeds 0–1, `ssm_conflicts.py`) of the controller chosen
at i, relabelled `choice` (human's own runs where human was chosen), beside human's, so that `ssm_compare.py` and
`upstream_ssm.py` compare the choice as a whole against human driving. `chosen.csv`: the choice per intersection.

    .venv/bin/python docs/notes/issue-13-session25/choice_ssm.py --out /tmp/choice_ssm

SSM folders of the candidates (`--folders`, one `LEVEL|CANDIDATE=FOLDER[+FOLDER]` per item, `;`-separated) default
to the runs of sessions 22–25; human's are `/tmp/ssm_human` (the human rows of `../issue-13-session22/ssm/`).
`--chosen CSV` (session 26) assembles a given choice instead (e.g. the safety-constrained one, on held-out seeds).
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import polars as pl

ROOT = Path(__file__).resolve().parents[3]
NOTES = ROOT / "docs" / "notes"
spec = importlib.util.spec_from_file_location("measure_issue12", ROOT / "scripts" / "measure_issue12.py")
measure = importlib.util.module_from_spec(spec)
sys.modules["measure_issue12"] = measure
spec.loader.exec_module(measure)

S23 = "docs/notes/issue-13-session23"
COMBINE = ",".join(["docs/notes/issue-13-session22/sf_peak", f"{S23}/plan_peak_partial", f"{S23}/study10_peak_all",
                    f"{S23}/human_peak"])
FOLDERS = ";".join([
    "1.0|plan:safe_follow=2=docs/notes/issue-13-session22/ssm_sf",
    f"1.0|plan:suite=study={S23}/ssm_study+docs/notes/issue-13-session25/ssm_study_b",
    "0.1|plan=docs/notes/issue-13-session24/ssm_p0.1",
    "0.1|plan:suite=study=docs/notes/issue-13-session25/ssm_study_p0.1",
])


def read(folders: list[Path], kind: str, intersection: str) -> pl.DataFrame:
    frames = [pl.read_parquet(p) for f in folders for p in [f / f"{kind}_{intersection}.parquet"] if p.is_file()]
    return pl.concat(frames, how="diagonal_relaxed") if frames else pl.DataFrame()


def inputs(combine: str, select: str, folders: str) -> tuple[pl.DataFrame, list[str], dict[tuple[float, str], list[Path]]]:
    """The E runs of ``--combine`` (failed ones left out, with their adoption), the candidates of ``--select`` and
    the SSM folders of ``--folders`` by (adoption, candidate)."""
    runs = measure.with_adoption(measure.combined_runs([ROOT / f for f in combine.split(",")]))
    runs = runs.filter(~pl.col("failed").fill_null(False))
    candidates = [c for c in select.split(";") if c]
    sources: dict[tuple[float, str], list[Path]] = {}
    for item in folders.split(";"):
        key, paths = item.rsplit("=", 1)
        level, candidate = key.split("|", 1)
        sources[(float(level), candidate)] = [ROOT / f for f in paths.split("+")]
    return runs, candidates, sources


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--combine", default=COMBINE)
    parser.add_argument("--select", default="plan;plan:safe_follow=2;plan:suite=study")
    parser.add_argument("--folders", default=FOLDERS)
    parser.add_argument("--human", type=Path, default=Path("/tmp/ssm_human"))
    parser.add_argument("--suites", default="neuralmoves,study")
    parser.add_argument("--chosen", type=Path,
                        help="a choice to assemble instead of computing it (columns suite, adoption, intersection, "
                             "chosen; session 26's `safe_choice.py` writes one)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    runs, candidates, sources = inputs(args.combine, args.select, args.folders)
    chosen_rows = []
    for suite in args.suites.split(","):
        mine = runs.filter(pl.col("suite") == suite)
        human = mine.filter(pl.col("controller") == "human")
        for level in sorted({lv for lv, _ in sources}, reverse=True):
            level_runs = pl.concat([human, mine.filter(pl.col("controller").is_in(candidates) & (pl.col("adoption") == level))])
            if args.chosen is not None:
                given = pl.read_csv(args.chosen, schema_overrides={"intersection": pl.String})
                choice = given.filter((pl.col("suite") == suite) & (pl.col("adoption") == level)).select(
                    "intersection", "chosen").sort(pl.col("intersection").cast(pl.Int64))
                if not choice.height:
                    raise SystemExit(f"{args.chosen}: no choice for suite {suite} at adoption {level:g}")
            else:
                choice = measure.choose(level_runs, candidates).sort("intersection")
            out = args.out / f"{suite}_{level:g}"
            out.mkdir(parents=True, exist_ok=True)
            for intersection, chosen in choice.select(pl.col("intersection").cast(pl.String), "chosen").iter_rows():
                chosen_rows.append({"suite": suite, "adoption": level, "intersection": intersection, "chosen": chosen})
                folders = [args.human] if chosen == "human" else sources[(level, chosen)]
                parts = {}
                for kind in ("conflicts", "runs"):
                    frame = read(folders, kind, intersection)
                    if chosen == "human":
                        frame = frame.filter(pl.col("controller") == "human")
                    else:
                        frame = frame.filter(pl.col("controller") != "human")
                    if not frame.height and kind == "runs":
                        raise SystemExit(f"no SSM runs of `{chosen}` at intersection {intersection} in {folders}")
                    parts[kind] = frame.with_columns(controller=pl.lit("choice")) if frame.height else frame
                for kind, frame in parts.items():
                    frame.write_parquet(out / f"{kind}_{intersection}.parquet")
            print(f"{suite} {level:g}: " + ", ".join(f"{c} {n}" for c, n in
                  choice.group_by("chosen").len().sort("chosen").iter_rows()) + f" → {out}")
    pl.DataFrame(chosen_rows).write_csv(args.out / "chosen.csv")


if __name__ == "__main__":
    main()
