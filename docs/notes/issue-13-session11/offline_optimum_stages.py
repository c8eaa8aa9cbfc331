"""Offline per-vehicle optimum vs the DP's stage settings (diagnostic, session 11)."""
import sys, time, json
import polars as pl
from ecorust.sumo import dataset_scenario, run_many
from ecorust.control.optimum import per_vehicle_optimum, optimum_summary
from ecorust.control.plan import PlanSettings
from ecorust.emissions import load_suite

def main():
    ints = [3, 8, 12, 16, 24]
    tasks = [(dataset_scenario("salt-lake-city", str(i), hour="peak", penetration=1.0, horizon_steps=600), "human", 0) for i in ints]
    results = run_many(tasks, workers=2, score_emissions=False)
    suite = load_suite("neuralmoves")
    variants = {
        "default": {},
        "stages10": {"stages": 10},
        "stages6": {"stages": 6},
        "min15": {"min_stage": 15.0},
        "min30": {"min_stage": 30.0},
        "step0.5": {"speed_step": 0.5},
        "step0.25": {"speed_step": 0.25},
    }
    for name, kw in variants.items():
        t0 = time.time()
        frames = [per_vehicle_optimum(r, suite, settings=PlanSettings(stop_penalty=0.0, **kw)) for r in results]
        s = optimum_summary(pl.concat(frames, how="diagonal_relaxed"))
        print(json.dumps({"variant": name, "s": round(time.time() - t0, 1), **{k: round(v, 3) for k, v in s.items()}}), flush=True)


if __name__ == "__main__":
    main()
