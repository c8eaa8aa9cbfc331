"""Upstream conflicts, per run and per vehicle, by TTC level and by the ego's speed (issue 13, session 24).

Session 22 found the default `plan`'s mean minimum TTC over conflicts 0.077 s shorter than human driving's, most of
it upstream of the modeled approaches (feeders and ghost segments, where no vehicle is controlled), where the
conflicts rise by 28 %. This tells *more* traffic from *closer* traffic there: for the upstream conflicts of
`ssm_conflicts.py` (ego segment null), controller − human, paired by intersection and seed, 95 % bootstrap over
intersections (2,000 draws, seed 0):

1. conflicts per run in each TTC bin (0–0.5, 0.5–1, …, 2.5–3 s), and the same per 1,000 vehicles through the
   intersection (`vehicles_through` of the run: the vehicle count that crossed the upstream segments);
2. the same split by the closing speed at the minimum-TTC time (`speed_difference_mps`; the ego's own speed is
   not recorded upstream): below 2 m/s (creeping up in a slow queue), 2–5 m/s, above 5 m/s (running up to a
   queue tail);
3. the mean minimum TTC upstream with each intersection's conflicts reweighted to human's mix of closing-speed
   classes (what the mean would be had only the mix not changed).

    .venv/bin/python docs/notes/issue-13-session24/upstream_ssm.py [--place upstream|modeled|all] HUMAN_FOLDER CONTROLLER_FOLDER [...]

`--place modeled` takes the conflicts on the modeled approach, junction and exit instead (ego segment set), `all`
every conflict; the default is upstream.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import polars as pl

BINS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
SPEEDS = (("closing < 2 m/s", 0.0, 2.0), ("closing 2–5 m/s", 2.0, 5.0), ("closing > 5 m/s", 5.0, 1e9))
KEYS = ["intersection", "seed"]

# The bootstrap and the format of session 22's `ssm_compare.py` (2,000 draws), so both scripts' intervals agree.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "issue-13-session22"))
from ssm_compare import boot, fmt  # noqa: E402


def paired(counts: pl.DataFrame, runs: pl.DataFrame, controller: str, per_vehicle: bool) -> tuple[np.ndarray, float]:
    """Per intersection, the mean over seeds of (controller − human) of `n` (per 1,000 vehicles through if asked),
    and human's mean of `n` over the intersections."""
    both = (runs.filter(pl.col("controller") == "human").select(*KEYS, pl.col("vehicles_through").alias("vh"))
            .join(runs.filter(pl.col("controller") == controller).select(*KEYS, pl.col("vehicles_through").alias("vc")), on=KEYS))
    frame = (both.join(counts.filter(pl.col("controller") == "human").select(*KEYS, pl.col("n").alias("h")), on=KEYS, how="left")
             .join(counts.filter(pl.col("controller") == controller).select(*KEYS, pl.col("n").alias("c")), on=KEYS, how="left")
             .fill_null(0))
    if per_vehicle:
        frame = frame.with_columns(h=1000 * pl.col("h") / pl.col("vh"), c=1000 * pl.col("c") / pl.col("vc"))
    # Sorted, so that the bootstrap draws the same intersections on every run.
    per = frame.group_by("intersection").agg((pl.col("c") - pl.col("h")).mean().alias("d"), pl.col("h").mean()).sort("intersection")
    return per["d"].to_numpy().astype(float), float(per["h"].mean())


def main() -> None:
    arguments = sys.argv[1:]
    place = "upstream"
    if arguments[:1] == ["--place"]:
        place, arguments = arguments[1], arguments[2:]
    folders = [Path(item) for item in arguments]
    conflicts = pl.concat([pl.read_parquet(p) for f in folders for p in sorted(f.glob("conflicts_*.parquet"))], how="diagonal_relaxed")
    runs = pl.concat([pl.read_parquet(p) for f in folders for p in sorted(f.glob("runs_*.parquet"))], how="diagonal_relaxed")
    where = {"upstream": pl.col("ego_segment").is_null(), "modeled": pl.col("ego_segment").is_not_null(),
             "all": pl.lit(True)}[place]
    up = (conflicts.filter(where)
          .with_columns(pl.col("ttc_s").fill_nan(None), pl.col("speed_difference_mps").fill_nan(None))
          .filter(pl.col("ttc_s") <= 3.0))
    print(f"{runs['intersection'].n_unique()} intersections, seeds {sorted(runs['seed'].unique().to_list())}; "
          f"{place} conflicts (minimum TTC within 3 s; upstream: ego segment null)")
    for controller in [c for c in runs["controller"].unique(maintain_order=True).to_list() if c != "human"]:
        rng = np.random.default_rng(0)
        # Over the (intersection, seed) runs both have, as every paired figure below.
        both = (runs.filter(pl.col("controller") == "human").select(KEYS)
                .join(runs.filter(pl.col("controller") == controller).select(KEYS), on=KEYS))
        through = (runs.filter(pl.col("controller").is_in(["human", controller])).join(both, on=KEYS)
                   .group_by("controller").agg(pl.col("vehicles_through").mean()))
        vt = dict(through.iter_rows())
        upc = up.join(both, on=KEYS)
        print(f"\n## {controller} − human (vehicles through per run: human {vt['human']:.0f}, {controller} {vt[controller]:.0f})")
        print("TTC bin            per run: human, difference [95 %]          per 1,000 vehicles through: human, difference")
        for low, high in zip(BINS[:-1], BINS[1:]):
            counts = upc.filter((pl.col("ttc_s") >= low) & (pl.col("ttc_s") < high if high < 3.0 else pl.col("ttc_s") <= high)) \
                .group_by("controller", *KEYS).len("n").with_columns(pl.col("n").cast(pl.Int64))
            d, h = paired(counts, runs, controller, False)
            dv, hv = paired(counts, runs, controller, True)
            print(f"  {low:.1f}–{high:.1f} s: {h:8.1f}  {fmt(boot(d, rng), 1):24s}   {hv:7.1f}  {fmt(boot(dv, rng), 1)}")
        print("by the closing speed at the minimum-TTC time (all TTC bins; per run, per 1,000 vehicles; mean minimum TTC):")
        for name, low, high in SPEEDS:
            mine = upc.filter((pl.col("speed_difference_mps") >= low) & (pl.col("speed_difference_mps") < high))
            counts = mine.group_by("controller", *KEYS).len("n").with_columns(pl.col("n").cast(pl.Int64))
            d, h = paired(counts, runs, controller, False)
            dv, hv = paired(counts, runs, controller, True)
            severe = mine.filter(pl.col("ttc_s") < 1.0).group_by("controller", *KEYS).len("n").with_columns(pl.col("n").cast(pl.Int64))
            ds, hs = paired(severe, runs, controller, False)
            m = mine.group_by("controller").agg(pl.col("ttc_s").mean())
            mt = dict(m.iter_rows())
            print(f"  {name:16s}: {h:8.1f} {fmt(boot(d, rng), 1):24s} {hv:7.1f} {fmt(boot(dv, rng), 1):22s}"
                  f" TTC<1 s {hs:5.1f} {fmt(boot(ds, rng), 1):20s} mean TTC human {mt.get('human', float('nan')):.3f} s, "
                  f"{controller} {mt.get(controller, float('nan')):.3f} s")
        # 3. Reweighting to human's speed-class mix.
        classed = upc.with_columns(cls=pl.when(pl.col("speed_difference_mps") < 2).then(0).when(pl.col("speed_difference_mps") < 5).then(1).otherwise(2))
        cell = classed.group_by("controller", "intersection", "cls").agg(pl.col("ttc_s").mean().alias("m"), pl.len().alias("n"))
        h = cell.filter(pl.col("controller") == "human").select("intersection", "cls", pl.col("m").alias("mh"), pl.col("n").alias("nh"))
        c = cell.filter(pl.col("controller") == controller).select("intersection", "cls", pl.col("m").alias("mc"), pl.col("n").alias("nc"))
        j = h.join(c, on=["intersection", "cls"])
        per = j.group_by("intersection").agg(
            raw=((pl.col("mc") * pl.col("nc")).sum() / pl.col("nc").sum()) - ((pl.col("mh") * pl.col("nh")).sum() / pl.col("nh").sum()),
            mix=((pl.col("mc") * pl.col("nh")).sum() / pl.col("nh").sum()) - ((pl.col("mh") * pl.col("nh")).sum() / pl.col("nh").sum())
        ).sort("intersection")
        print(f"mean minimum TTC {place}, controller − human (per intersection, pooled seeds): as measured "
              f"{fmt(boot(per['raw'].to_numpy().astype(float), rng), 3)} s; at human's closing-speed mix "
              f"{fmt(boot(per['mix'].to_numpy().astype(float), rng), 3)} s")
        shares = classed.group_by("controller", "cls").len().with_columns(share=pl.col("len") / pl.col("len").sum().over("controller"))
        print("  closing-speed mix (< 2 / 2–5 / > 5 m/s): " + "; ".join(
            f"{who} " + " / ".join(f"{v:.1%}" for v in shares.filter(pl.col("controller") == who).sort("cls")["share"].to_list())
            for who in ("human", controller)))


if __name__ == "__main__":
    main()
