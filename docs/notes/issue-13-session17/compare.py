"""E per controller and paired differences across measure_issue12.py folders (issue 13, session 17;
`--seeds N`, added in session 18, keeps seeds 0 … N − 1 of every folder, so that a 2-seed screen is paired with
the same seeds of a 5-seed run; `--adoption A` keeps the controlled runs at adoption A, e.g. 0.2, read from the
scenario key's last part, and the human runs).

A folder's controller labels get the suffix after `:` (e.g. `exit_screen:@nolift`), so that the same spec
measured with other code or settings stays apart. E = 1 − Σ CO2 per vehicle (controller) / Σ (human) over the
intersections' means over seeds; 95 % bootstrap over intersections (2,000 resamples; paired differences 4,000,
seed 0). Failed runs are left out. Run from the repository root:

    .venv/bin/python docs/notes/issue-13-session17/compare.py docs/notes/issue-13-session17/lift_screen: \
        docs/notes/issue-13-session17/exit_screen:@nolift

    .venv/bin/python docs/notes/issue-13-session17/compare.py --seeds 2 docs/notes/issue-13-session18/plan_q_screen: \
        docs/notes/issue-13-session17/full: docs/notes/issue-13-session18/brisk_peak:
"""
import sys

import numpy as np
import polars as pl

arguments = sys.argv[1:]
seeds = adoption = None
while arguments[:1] in (["--seeds"], ["--adoption"]):
    if arguments[0] == "--seeds":
        seeds = int(arguments[1])
    else:
        adoption = float(arguments[1])
    arguments = arguments[2:]
frames = []
for item in arguments:
    folder, _, suffix = item.partition(":")
    frame = pl.read_parquet(f"{folder}/runs.parquet").filter(~pl.col("failed").fill_null(False))
    if seeds is not None:
        frame = frame.filter(pl.col("seed") < seeds)
    if adoption is not None:  # the level is the scenario key's last part (`…/p0.2`); human runs are kept
        frame = frame.filter((pl.col("controller") == "human")
                             | pl.col("scenario_key").str.ends_with(f"/p{adoption:g}"))
    frame = frame.with_columns(pl.when(pl.col("controller") == "human").then(pl.col("controller"))
                               .otherwise(pl.col("controller") + suffix).alias("controller"))
    frames.append(frame)
runs = pl.concat(frames, how="diagonal_relaxed").unique(subset=["controller", "intersection", "seed", "suite"],
                                                         keep="first", maintain_order=True)
rng = np.random.default_rng(0)
for suite in runs["suite"].unique().sort():
    r = runs.filter(pl.col("suite") == suite)
    human = r.filter(pl.col("controller") == "human").group_by("intersection").agg(
        h=pl.col("co2_g_per_vehicle").mean(), th=pl.col("throughput_vph").mean(), wh=pl.col("upstream_wait_s").mean())
    controllers = [c for c in r["controller"].unique().sort() if c != "human"]
    per = {}
    for c in controllers:
        g = (r.filter(pl.col("controller") == c).group_by("intersection")
             .agg(c=pl.col("co2_g_per_vehicle").mean(), tc=pl.col("throughput_vph").mean(),
                  wc=pl.col("upstream_wait_s").mean())
             .join(human, on="intersection").sort("intersection"))
        per[c] = g
        idx = rng.integers(0, g.height, (2000, g.height))
        cc, hh = g["c"].to_numpy(), g["h"].to_numpy()
        e = 100 * (1 - cc.sum() / hh.sum())
        b = 100 * (1 - cc[idx].sum(1) / hh[idx].sum(1))
        throughput = 100 * (g["tc"].sum() / g["th"].sum() - 1)
        print(f"{suite:12s} {c:48s} n={g.height} E {e:6.2f} % [{np.percentile(b, 2.5):.2f}, {np.percentile(b, 97.5):.2f}]"
              f"  throughput {throughput:+.1f} %  upstream wait {g['wc'].mean():.1f} s (human {g['wh'].mean():.1f})")
    for i, a in enumerate(controllers):
        for b_name in controllers[i + 1:]:
            j = per[a].join(per[b_name].select("intersection", pl.col("c").alias("cb")), on="intersection")
            ca, cb, hh = j["c"].to_numpy(), j["cb"].to_numpy(), j["h"].to_numpy()
            idx = rng.integers(0, j.height, (4000, j.height))
            d = 100 * (cb.sum() - ca.sum()) / hh.sum()
            bd = 100 * (cb[idx].sum(1) - ca[idx].sum(1)) / hh[idx].sum(1)
            print(f"   {suite:10s} E({a}) − E({b_name}) = {d:+.2f} points [{np.percentile(bd, 2.5):+.2f}, "
                  f"{np.percentile(bd, 97.5):+.2f}]")
