"""The stop-penalty choice on held-out seeds, and the share of the 100 % benefit at 20 % and 10 % (issue 13, session 22).

The stop penalty −10 g was chosen on seeds 0–1 (`sp_screen/`, `entry_screen/`); seeds 2–4 of the 5-seed run
(`spm10_peak/`) were not used for the choice. Per suite and adoption level: E of `plan` (10 g, session 17's `full/`
and session 21's `plan_peak_partial/`) and of `plan:stop_penalty=-10` on seeds 2–4 alone, and their paired
difference; then, on all 5 seeds, E(20 %) / E(100 %) and E(10 %) / E(100 %) for both (paired bootstrap: the same
resampled intersections at both levels). E = 1 − Σ CO2 per vehicle (controller) / Σ (human) over the
intersections' means over seeds, as in compare.py; 95 % bootstrap over intersections (4,000 resamples, seed 0).

    .venv/bin/python docs/notes/issue-13-session22/heldout.py
"""
import numpy as np
import polars as pl

S17, S18, HERE = "docs/notes/issue-13-session17", "docs/notes/issue-13-session18", "docs/notes/issue-13-session22"
CANDIDATES = {  # label → (controller, {level: folder})
    "plan (10 g)": ("plan", {"1": f"{S17}/full", "0.2": f"{S18}/plan_peak_partial", "0.1": f"{S18}/plan_peak_partial"}),
    "plan:stop_penalty=-10": ("plan:stop_penalty=-10", {level: f"{HERE}/spm10_peak" for level in ("1", "0.2", "0.1")}),
}


def means(folder: str, controller: str, level: str, seeds: range) -> pl.DataFrame:
    runs = pl.read_parquet(f"{folder}/runs.parquet").filter(~pl.col("failed").fill_null(False) & pl.col("seed").is_in(list(seeds)))
    mine = runs.filter((pl.col("controller") == controller) & pl.col("scenario_key").str.ends_with(f"/p{level}"))
    human = runs.filter(pl.col("controller") == "human")
    agg = lambda frame, name: frame.group_by("suite", "intersection").agg(pl.col("co2_g_per_vehicle").mean().alias(name))  # noqa: E731
    return agg(mine, "c").join(agg(human, "h"), on=["suite", "intersection"]).sort("suite", "intersection")


def e(h: np.ndarray, c: np.ndarray) -> np.ndarray:
    return 100 * (1 - c.sum(-1) / h.sum(-1))


def interval(values: np.ndarray) -> str:
    return f"[{np.percentile(values, 2.5):.2f}, {np.percentile(values, 97.5):.2f}]"


rng = np.random.default_rng(0)
print("held-out seeds 2–4:")
for level in ("1", "0.2", "0.1"):
    (a_label, (a_spec, a_dirs)), (b_label, (b_spec, b_dirs)) = CANDIDATES.items()
    a = means(a_dirs[level], a_spec, level, range(2, 5))
    b = means(b_dirs[level], b_spec, level, range(2, 5)).rename({"c": "cb", "h": "hb"})
    both = a.join(b, on=["suite", "intersection"])
    for suite in both["suite"].unique().sort():
        g = both.filter(pl.col("suite") == suite)
        h, ca, cb = g["h"].to_numpy(), g["c"].to_numpy(), g["cb"].to_numpy()
        idx = rng.integers(0, g.height, (4000, g.height))
        print(f"  {level:>3s} {suite:12s} {a_label} {e(h, ca):5.2f} % {interval(e(h[idx], ca[idx]))}   "
              f"{b_label} {e(h, cb):5.2f} % {interval(e(h[idx], cb[idx]))}   paired {e(h, cb) - e(h, ca):+.2f} points "
              f"{interval(e(h[idx], cb[idx]) - e(h[idx], ca[idx]))}  (n={g.height})")
print("share of the 100 % benefit, seeds 0–4:")
for label, (spec, dirs) in CANDIDATES.items():
    top = means(dirs["1"], spec, "1", range(5))
    for level in ("0.2", "0.1"):
        low = means(dirs[level], spec, level, range(5)).rename({"c": "low", "h": "h_low"})
        both = top.join(low, on=["suite", "intersection"])
        for suite in both["suite"].unique().sort():
            g = both.filter(pl.col("suite") == suite)
            h, c, lo = g["h"].to_numpy(), g["c"].to_numpy(), g["low"].to_numpy()
            idx = rng.integers(0, g.height, (4000, g.height))
            share = 100 * (h.sum() - lo.sum()) / (h.sum() - c.sum())
            boot = 100 * (h[idx].sum(1) - lo[idx].sum(1)) / (h[idx].sum(1) - c[idx].sum(1))
            print(f"  {label:24s} {suite:12s} E({level}) / E(1) = {share:5.1f} % {interval(boot)}  (n={g.height})")
