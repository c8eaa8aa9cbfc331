"""Paired difference of E net of the upstream wait, A − B in points (see e_upstream.py for E_w).

    .venv/bin/python e_net_paired.py DIR[,DIR…] "A|B" [SUITE]

Per intersection the sums over the seeds all three runs share; 100·Σ(net_B − net_A)/Σ g_human, with a
95 % bootstrap over intersections (4,000 draws, seed 0). The idle rate is e_upstream.py's.
"""
import sys

import numpy as np
import polars as pl

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from e_upstream import idle_rates  # noqa: E402

frames = [pl.read_parquet(f"{d}/runs.parquet") for d in sys.argv[1].split(",")]
runs = pl.concat(frames, how="diagonal_relaxed").filter(~pl.col("failed").fill_null(False))
runs = runs.with_columns(adoption=pl.col("scenario_key").str.extract(r"/p([0-9.]+)$").cast(pl.Float64))
runs = runs.unique(subset=["suite", "controller", "scenario_key", "seed"], keep="first")
a, b = sys.argv[2].split("|")
suites = [sys.argv[3]] if len(sys.argv) > 3 else sorted(runs["suite"].unique().to_list())
rates = idle_rates(suites)
for suite in suites:
    mine = runs.filter(pl.col("suite") == suite)
    human = mine.filter(pl.col("controller") == "human").select("intersection", "seed", hg=pl.col("co2_g_per_vehicle"), hw=pl.col("upstream_wait_s"))
    for level in sorted(set(mine.filter(pl.col("controller") == a)["adoption"].to_list()) & set(mine.filter(pl.col("controller") == b)["adoption"].to_list())):
        parts = []
        for name, tag in ((a, "a"), (b, "b")):
            part = mine.filter((pl.col("controller") == name) & (pl.col("adoption") == level)).join(human, on=["intersection", "seed"])
            parts.append(part.select("intersection", "seed", "hg", pl.col("co2_g_per_vehicle").alias(tag),
                                     (pl.col("co2_g_per_vehicle") + rates[suite] * (pl.col("upstream_wait_s") - pl.col("hw"))).alias(f"{tag}_net")))
        joined = parts[0].join(parts[1].drop("hg"), on=["intersection", "seed"]).drop_nulls()
        per = joined.group_by("intersection").agg(pl.col("hg", "a", "b", "a_net", "b_net").sum()).sort("intersection")
        hg, an, bn, ag, bg = (per[c].to_numpy() for c in ("hg", "a_net", "b_net", "a", "b"))
        rng = np.random.default_rng(0)
        picks = rng.integers(0, len(hg), size=(4000, len(hg)))
        for label, x, y in (("E", ag, bg), ("E net", an, bn)):
            point = 100 * (y.sum() - x.sum()) / hg.sum()
            values = 100 * (y[picks].sum(1) - x[picks].sum(1)) / hg[picks].sum(1)
            print(f"{suite} p={level}: {label} {a} − {b}: {point:+.2f} points [{np.percentile(values, 2.5):+.2f}, "
                  f"{np.percentile(values, 97.5):+.2f}] ({len(hg)} intersections, {joined.height} runs)")
