"""95 % bootstrap over intersections of each group's CO2 cut and share of the saving (followers.py's output).

    .venv/bin/python docs/notes/issue-13-session23/followers_ci.py docs/notes/issue-13-session23/followers10
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import polars as pl


def main() -> None:
    table = pl.read_parquet(Path(sys.argv[1]) / "vehicles.parquet")
    table = table.with_columns(pl.when(pl.col("group").str.starts_with("behind")).then(pl.lit("behind 1-8"))
                               .otherwise(pl.col("group")).alias("coarse"))
    rng = np.random.default_rng(0)
    for suite in ("neuralmoves", "study"):
        part = table.filter(pl.col("suite") == suite)
        sums = part.group_by("intersection", "group").agg(pl.col("human").sum(), pl.col("controlled").sum(), pl.len())
        coarse = part.group_by("intersection", "coarse").agg(pl.col("human").sum(), pl.col("controlled").sum(),
                                                            pl.len()).rename({"coarse": "group"})
        sums = pl.concat([sums, coarse.filter(pl.col("group") == "behind 1-8")])
        intersections = sorted(part["intersection"].unique().to_list())
        groups = sorted(sums["group"].unique().to_list())
        human = np.zeros((len(intersections), len(groups)))
        controlled = np.zeros_like(human)
        for row in sums.iter_rows(named=True):
            i, g = intersections.index(row["intersection"]), groups.index(row["group"])
            human[i, g], controlled[i, g] = row["human"], row["controlled"]
        fine = [g != "behind 1-8" for g in groups]
        draws = rng.integers(0, len(intersections), size=(4000, len(intersections)))
        h, c = human[draws].sum(axis=1), controlled[draws].sum(axis=1)
        cut = 100 * (1 - c / h)
        share = 100 * (h - c) / (h[:, fine] - c[:, fine]).sum(axis=1, keepdims=True)
        h0, c0 = human.sum(axis=0), controlled.sum(axis=0)
        total = 100 * (h0[fine] - c0[fine]).sum() / h0[fine].sum()
        print(f"{suite}: total cut {total:.2f} % over {len(intersections)} intersections")
        for g, name in enumerate(groups):
            lo, hi = np.percentile(cut[:, g], [2.5, 97.5])
            slo, shi = np.percentile(share[:, g], [2.5, 97.5])
            point_share = 100 * (h0[g] - c0[g]) / (h0[fine] - c0[fine]).sum()
            print(f"  {name:11s} cut {100 * (1 - c0[g] / h0[g]):5.2f} % [{lo:5.2f}, {hi:5.2f}]   "
                  f"share of saving {point_share:5.1f} % [{slo:5.1f}, {shi:5.1f}]")


if __name__ == "__main__":
    main()
