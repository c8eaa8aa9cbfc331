import sys, numpy as np, polars as pl
from ecorust.sumo import dataset_scenario, run
from ecorust.control import get_controller
inter = sys.argv[1]; steps = int(sys.argv[2]); spec = sys.argv[3]; pen = float(sys.argv[4]) if len(sys.argv) > 4 else 1.0
rec = []
c = get_controller(spec)
reset = c.reset
def wrap_reset(*a, **k):
    out = reset(*a, **k)
    p = c._planner
    class P:
        planned = property(lambda s: p.planned)
        def act(self_, *args):
            acc, kinds = p.act(*args)
            now, lane_key, dist, spd, keys, rows, speed = args[:7]
            w = args[-1]
            for j in range(len(rows)):
                r = rows[j]
                if r < 0: continue
                same = (lane_key == lane_key[r]) & (dist < dist[r])
                if same.any():
                    k = np.flatnonzero(same)[np.argmax(dist[same])]
                    gap, lv = dist[r] - dist[k], spd[k]
                else:
                    gap, lv = np.inf, np.nan
                pl_ = p.plan_of(int(keys[j]))
                ps = np.nan; arr = np.nan
                if pl_ is not None:
                    kind, ds_, vs_, arr, co2, at = pl_
                    ds_ = np.array(ds_); vs_ = np.array(vs_)
                    ps = float(np.interp(-dist[r], -ds_, vs_))
                    arr = at + arr
                rec.append(dict(t=now, key=int(keys[j]), d=dist[r], v=speed[j], kind=int(kinds[j]), acc=acc[j], planv=ps, arr=arr, gap=gap, lv=lv, g0=w[j,0,0], g0e=w[j,0,1]))
            return acc, kinds
        def __getattr__(self_, n): return getattr(p, n)
    c._planner = P()
    return out
c.reset = wrap_reset
sc = dataset_scenario("salt-lake-city", inter, hour="peak", penetration=pen, horizon_steps=steps)
r = run(sc, c, 0, safety=False, score_emissions=False)
d = pl.DataFrame(rec)
d.write_parquet(f"trace_{inter}_{spec.replace(':', '_')}.parquet")
cr = d.filter((pl.col("v") >= 0.5) & (pl.col("v") < 3)).group_by("key").agg(n=pl.len(), glide=(pl.col("kind") == 1).sum()).sort("n", descending=True)
print(cr.head(10))
