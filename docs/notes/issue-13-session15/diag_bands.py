"""CO2, standing and crawling per vehicle by distance from the approach entry (issue 13, session 15).

Two single-lane three-leg test junctions (the ones of `tests/unit/control/test_plan.py`), 100 %
adoption, seed 0, 600 steps, neuralmoves at 20 °C / 50 %: `human`, `plan` and
`plan:entry_busy=100`. Distance is integrated from the speed from the vehicle's first row on the
approach; bands of 50 m (the last holds everything from 200 m on). With arguments, a Salt Lake City
intersection instead (its approaches pooled). Run from the repository root:

    .venv/bin/python docs/notes/issue-13-session15/diag_bands.py [INTERSECTION HOUR STEPS]
"""

import sys

import numpy as np
import polars as pl

from ecorust.emissions import load_suite
from ecorust.sumo import Leg, Scenario, run
from ecorust.sumo.signal import default_plan


def three_legs(key, length_m, inflow, cross_inflow, ratio, cross_ratio, steps=600):
    legs = (
        Leg("A", 1, 1, length_m, 13.9, inflow_vph_per_lane=inflow, signal_time_ratio=ratio),
        Leg("B", 1, 1, length_m, 13.9, angle_deg=90.0, inflow_vph_per_lane=cross_inflow, signal_time_ratio=cross_ratio),
        Leg("C", 1, 1, length_m, 13.9, angle_deg=180.0, inflow_vph_per_lane=inflow, signal_time_ratio=ratio),
    )
    return Scenario(key, legs, default_plan(legs), penetration=1.0, horizon_steps=steps)


def main():
    suite = load_suite("neuralmoves")
    if len(sys.argv) > 1:
        from ecorust.sumo import dataset_scenario

        intersection, hour, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
        scenarios = {f"SLC {intersection} {hour}": dataset_scenario("salt-lake-city", intersection, hour=hour,
                                                                  penetration=1.0, horizon_steps=steps)}
    else:
        scenarios = {"250 m, 500 veh/h": three_legs("bands-250", 250.0, 500.0, 300.0, 0.4, 0.4),
                     "150 m, 700 veh/h": three_legs("bands-150", 150.0, 700.0, 300.0, 0.45, 0.35)}
    for name, scenario in scenarios.items():
        for spec in ("human", "plan", "plan:entry_busy=100"):
            result = run(scenario, spec, seed=0, safety=False)
            t = result.trajectories.sort("vehicle_id", "t")
            model = suite.model_index(t["vehicle_class"], t["fuel"], t["model_year"])
            grams = suite.rate_g_per_s(t["speed"].to_numpy(), t["accel"].to_numpy(), t["grade"].to_numpy(),
                                       np.asarray(model), 20.0, 50.0) * scenario.step_s
            approach = (t.with_columns(g=pl.Series(grams)).filter(pl.col("segment") == "approach")
                        .with_columns(x=(pl.col("speed") * scenario.step_s).cum_sum().over("vehicle_id")))
            n = approach["vehicle_id"].n_unique()
            bands = (approach.with_columns(band=(pl.col("x") // 50 * 50).clip(upper_bound=200).cast(pl.Int64))
                     .group_by("band").agg(g=pl.col("g").sum() / n,
                                           stand_s=(pl.col("speed") < 0.1).sum() * scenario.step_s / n,
                                           crawl_s=((pl.col("speed") >= 0.1) & (pl.col("speed") < 3.0)).sum()
                                           * scenario.step_s / n).sort("band"))
            print(f"{name} · {spec}: CO2 {float(result.emissions['co2_g_per_vehicle'][0]):.1f} g/veh, "
                  f"upstream wait {result.metrics['upstream_wait_s']:.1f} s, throughput {result.metrics['throughput_veh']:.0f}")
            for row in bands.iter_rows(named=True):
                print(f"    from {row['band']:>3} m: {row['g']:5.1f} g, standing {row['stand_s']:4.1f} s, "
                      f"crawling (0.1–3 m/s) {row['crawl_s']:4.1f} s")


if __name__ == "__main__":
    main()
