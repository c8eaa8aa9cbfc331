import sys, polars as pl
from ecorust.sumo import dataset_scenario, run
from ecorust.sumo.metrics import complete_vehicle_ids
from ecorust.emissions import load_suite, DEFAULT_CONDITIONS
pl.Config.set_tbl_rows(80); pl.Config.set_tbl_cols(20); pl.Config.set_tbl_width_chars(250)
inters = sys.argv[1].split(","); steps = int(sys.argv[2]); ctrls = sys.argv[3].split(";"); seeds = [int(s) for s in sys.argv[4].split(",")]
suite = load_suite(sys.argv[5] if len(sys.argv) > 5 else "neuralmoves")
cond = DEFAULT_CONDITIONS.head(1)
rows = []
for i in inters:
    for c in ctrls:
        for seed in seeds:
            sc = dataset_scenario("salt-lake-city", i, hour="peak", penetration=1.0, horizon_steps=steps)
            r = run(sc, c, seed, safety=False, score_emissions=False)
            ids = complete_vehicle_ids(r)
            t = r.trajectories.filter(pl.col("vehicle_id").is_in(ids.implode()))
            t = t.with_columns(
                sp=pl.when(pl.col("speed") < 0.5).then(pl.lit("0 stand")).when(pl.col("speed") < 3).then(pl.lit("1 crawl<3")).when(pl.col("speed") < 8).then(pl.lit("2 slow3-8")).otherwise(pl.lit("3 fast>8")),
                ac=pl.when(pl.col("accel") > 0.2).then(pl.lit("acc")).when(pl.col("accel") < -0.2).then(pl.lit("dec")).otherwise(pl.lit("cru")))
            s = suite.score(t, cond, mode="exact", by=["sp", "ac"], dt=sc.step_s)
            n = len(ids)
            cnt = t.group_by("sp", "ac").agg(sec=pl.len() * sc.step_s)
            s = s.join(cnt, on=["sp", "ac"]).with_columns(g=pl.col("co2_g") / n, s=pl.col("sec") / n).select("sp", "ac", "g", "s")
            rows.append(s.with_columns(i=pl.lit(i), c=pl.lit(c), seed=pl.lit(seed), n=pl.lit(n)))
d = pl.concat(rows)
tot = d.group_by("c").agg(g=pl.col("g").sum() / (len(inters) * len(seeds)))
print(tot)
pv = d.group_by("c", "sp", "ac").agg(g=pl.col("g").sum() / (len(inters) * len(seeds)), s=pl.col("s").sum() / (len(inters) * len(seeds))).sort("sp", "ac", "c")
print(pv)
