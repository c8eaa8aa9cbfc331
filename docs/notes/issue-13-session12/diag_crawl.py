import sys, numpy as np, polars as pl
from collections import Counter
from ecorust.sumo import dataset_scenario, run
from ecorust.control import get_controller
inters = sys.argv[1].split(","); steps = int(sys.argv[2]); spec = sys.argv[3]
tot = Counter()
for inter in inters:
    c = get_controller(spec)
    reset = c.reset
    def wrap_reset(*a, **k):
        out = reset(*a, **k)
        p = c._planner
        class P:
            def act(self_, *args):
                acc, kinds = p.act(*args)
                now, lane_key, dist, spd, keys, rows, speed = args[:7]
                for j in range(len(rows)):
                    r = rows[j]
                    if r < 0: continue
                    v = speed[j]
                    if not (0.5 <= v < 3.0): 
                        tot["moving_other" if v >= 3 else "stand"] += 1
                        continue
                    same = (lane_key == lane_key[r]) & (dist < dist[r])
                    gap = (dist[r] - dist[same].max()) if same.any() else np.inf
                    near = "leader<15m" if gap < 15 else ("leader<40m" if gap < 40 else "free")
                    tot[f"crawl kind={int(kinds[j])} {near}"] += 1
                return acc, kinds
        c._planner = P()
        return out
    c.reset = wrap_reset
    sc = dataset_scenario("salt-lake-city", inter, hour="peak", penetration=1.0, horizon_steps=steps)
    r = run(sc, c, 0, safety=False, score_emissions=False)
for k, v in sorted(tot.items()):
    print(k, v)
