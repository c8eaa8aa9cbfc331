"""Share of the 100 % benefit reached at a lower adoption level, E(low) / E(100 %), per controller and suite,
with a 95 % bootstrap over intersections (4,000 resamples, seed 0; the same resampled intersections for both
levels, so the ratio is paired). E = 1 − Σ CO2 per vehicle (controller) / Σ (human) over the intersections'
means over seeds, as in compare.py. Run from the repository root:

    .venv/bin/python docs/notes/issue-13-session18/share.py
"""
import numpy as np
import polars as pl

HERE = "docs/notes/issue-13-session18"
FOLDERS = {  # controller → (folder at 100 %, folder at the lower levels)
    "plan": ("docs/notes/issue-13-session17/full", f"{HERE}/plan_peak_partial"),
    "brisk": (f"{HERE}/brisk_peak", f"{HERE}/brisk_peak_partial"),
}


def means(folder: str, controller: str, level: str) -> pl.DataFrame:
    runs = pl.read_parquet(f"{folder}/runs.parquet").filter(~pl.col("failed").fill_null(False))
    mine = runs.filter((pl.col("controller") == controller) & pl.col("scenario_key").str.ends_with(f"/p{level}"))
    human = runs.filter(pl.col("controller") == "human")
    agg = lambda frame, name: frame.group_by("suite", "intersection").agg(pl.col("co2_g_per_vehicle").mean().alias(name))
    return agg(mine, "c").join(agg(human, "h"), on=["suite", "intersection"])


rng = np.random.default_rng(0)
for controller, (full, partial) in FOLDERS.items():
    top = means(full, controller, "1")
    for level in ("0.2", "0.1"):
        low = means(partial, controller, level).rename({"c": "low", "h": "h_low"})
        both = top.join(low, on=["suite", "intersection"]).sort("suite", "intersection")
        for suite in both["suite"].unique().sort():
            g = both.filter(pl.col("suite") == suite)
            h, c, lo = g["h"].to_numpy(), g["c"].to_numpy(), g["low"].to_numpy()
            idx = rng.integers(0, g.height, (4000, g.height))
            share = 100 * (h.sum() - lo.sum()) / (h.sum() - c.sum())
            boot = 100 * (h[idx].sum(1) - lo[idx].sum(1)) / (h[idx].sum(1) - c[idx].sum(1))
            print(f"{controller:6s} {suite:12s} E({level}) / E(1) = {share:5.1f} % "
                  f"[{np.percentile(boot, 2.5):.1f}, {np.percentile(boot, 97.5):.1f}]  (n={g.height})")
