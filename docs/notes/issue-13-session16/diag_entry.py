"""Who crawls at the lane entry under `plan`, and why (issue 13, session 16).

The 250-m test junction of `diag_bands.py` (session 15), `plan`, 100 %, seed 0, 600 steps. Part 1: for the approach
rows in the first 50 m (distance integrated from the speed) at 0.1-3 m/s, the gap to the vehicle ahead on the same leg
and its speed. Part 2: for the controlled vehicles in the first 50 m of their lane at each step, the kind of their
current plan, its crossing time, and its planned speed where the vehicle is. Run from the repository root:

    .venv/bin/python docs/notes/issue-13-session16/diag_entry.py
"""
import sys

import numpy as np
import polars as pl
sys.path.insert(0, "docs/notes/issue-13-session15")
from diag_bands import three_legs
from ecorust.sumo import run
sc = three_legs("bands-250", 250.0, 500.0, 300.0, 0.4, 0.4)
for spec in ("human", "plan"):  # part 1
    r = run(sc, spec, seed=0, safety=False)
    a = r.trajectories.filter(pl.col("segment") == "approach").sort("vehicle_id", "t").with_columns(
        x=(pl.col("speed") * sc.step_s).cum_sum().over("vehicle_id"))
    a = a.sort("leg", "t", "x")
    a = a.with_columns(lx=pl.col("x").shift(-1).over(["leg", "t"]), lv=pl.col("speed").shift(-1).over(["leg", "t"]))
    c = a.filter((pl.col("x") < 50) & (pl.col("speed") >= 0.1) & (pl.col("speed") < 3))
    gap = (c["lx"] - c["x"] - 7.5).to_numpy()
    print(spec, "crawl rows in first 50 m:", c.height, "vehicles:", c["vehicle_id"].n_unique())
    if c.height:
        print("  leader gap quantiles (m):", np.nanquantile(gap, [0.1, 0.25, 0.5, 0.75, 0.9]).round(1), "no leader:", int(np.isnan(gap).sum()))
        print("  leader speed quantiles:", np.nanquantile(c["lv"].to_numpy(), [0.1, 0.5, 0.9]).round(2))
        print("  ego accel quantiles:", np.quantile(c["accel"].to_numpy(), [0.1, 0.5, 0.9]).round(2))
    # Two snapshots of leg A: (distance from the entry, speed) of every vehicle, front first.
    if c.height:
        ts = c.filter(pl.col("leg") == "A")["t"].unique().sort().to_list()
        for tt in ts[len(ts)//3: len(ts)//3 + 1] + ts[2*len(ts)//3: 2*len(ts)//3+1]:
            snap = a.filter((pl.col("leg") == "A") & (pl.col("t") == tt)).sort("x", descending=True)
            print(" t", tt, [(round(x), round(v, 1)) for x, v in zip(snap["x"], snap["speed"])])
import collections

from ecorust.control import plan as P

# part 2
rec = []
orig = P.PlanController.act
def act(self, obs, ids):
    acc = orig(self, obs, ids)
    st = self._simulation.step_arrays()
    pos = {v: i for i, v in enumerate(st.vehicle_ids)}
    w = P._windows(obs)
    now = float(self._simulation.time_s)
    for j, vid in enumerate(ids):
        i = pos.get(vid)
        if i is None or st.role[i] != 0: continue
        x = st.position_m[i]; v = st.speed_mps[i]
        if x < 50:
            p = self._planner.plan_of(int(st.index[i]))
            if p is None: continue
            kind, d, s, arr, co2, at = p
            dd = np.array(d); ss = np.array(s); ps = float(np.interp(-st.distance_to_stop_m[i], -dd, ss)) if len(dd) > 1 else np.nan
            rec.append((v < 3 and v >= 0.1, kind, at + arr - now, w[j, 0, 0], w[j, 1, 0], st.distance_to_stop_m[i], ps, v, float(np.min(ss)) if len(ss) else np.nan))
    return acc
P.PlanController.act = act
r = run(sc, "plan", seed=0, safety=False)
a = np.array(rec, dtype=float)
for crawl in (1, 0):
    m = a[:, 0] == crawl
    print("crawl" if crawl else "not crawl", int(m.sum()), "kinds", collections.Counter(a[m, 1].astype(int).tolist()))
    for k in (1, 2):
        mk = m & (a[:, 1] == k)
        if mk.sum():
            arr = a[mk, 2]; g1 = a[mk, 3]; g2 = a[mk, 4]
            print(f"  kind {k}: arrival-from-now q {np.quantile(arr,[.1,.5,.9]).round(1)}; arrival after first green start: {np.mean(arr > g1 + 0.0):.2f}, >= 2nd green start: {np.mean(arr >= g2 - 0.5):.2f}; dist {np.median(a[mk,5]):.0f}; planned v here q {np.nanquantile(a[mk,6],[.1,.5,.9]).round(1)}; actual v q {np.quantile(a[mk,7],[.1,.5,.9]).round(1)}; plan min v q {np.nanquantile(a[mk,8],[.1,.5,.9]).round(1)}")

# part 3: single plans (plan_single, neuralmoves, 2015 gasoline car) with and without the distance price
from ecorust.emissions import load_suite
from ecorust.control.plan import plan_single, PlanSettings
suite = load_suite("neuralmoves")
model = int(suite.model_index([21], ["gas"], [2015])[0])
def dsec(p):
    d, v = p["distance_m"], p["speed_mps"]
    m = d[1:] >= 0
    dt = 2 * (d[:-1] - d[1:]) / np.maximum(v[:-1] + v[1:], 1e-9)
    return float((0.5 * (d[:-1] + d[1:]) * dt)[m].sum())
for D, e in ((250, 45), (300, 50), (200, 40)):
    for w in (0, 1, 2, 5, 10, 20):
        p = plan_single(suite, model, D, 13.9, 13.9, e, settings=PlanSettings(distance_price=w))
        q = plan_single(suite, model, D, 13.9, 13.9, e, settings=PlanSettings(distance_price=w, allow_stop=0))
        print(D, e, w, p["kind"], round(p["co2_g"], 1), "| glide", round(q["co2_g"], 1), round(q["arrival_s"], 1), round(dsec(q)), np.round(q["speed_mps"][:22]).astype(int).tolist())
