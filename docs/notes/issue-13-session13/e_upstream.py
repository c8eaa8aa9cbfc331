"""E net of the extra upstream waiting, from `scripts/measure_issue12.py`'s runs.parquet.

E counts the CO2 of the vehicles that complete the approach; a vehicle kept from entering it (an
insertion backlog, a queue on the ghost's feeder) waits upstream and is not counted. Here each
run's CO2 per vehicle g is charged the idle CO2 of the change in its mean upstream wait W against
the human run of the same intersection and seed, at the fleet's mean idle rate I under the suite
(the demand of SLC intersection 0, peak, seed 0, at 20 °C / 50 %):

    E_w = 100 · (1 − Σ (g + I·(W − W_human)) / Σ g_human)

summed over intersection × seed, with a 95 % bootstrap over intersections (2,000 draws, seed 0).
E_w = E when a controller leaves the upstream wait unchanged.
Usage: .venv/bin/python e_upstream.py DIR[,DIR…] — the runs of every DIR joined (human from any).
"""
import sys

import numpy as np
import polars as pl

from ecorust.emissions import load_suite
from ecorust.sumo import dataset_scenario
from ecorust.sumo.simulation import Simulation


def idle_rates(suites):
    scenario = dataset_scenario("salt-lake-city", "0", hour="peak", penetration=0.0, horizon_steps=10)
    with Simulation(scenario, "human", safety=False) as simulation:
        simulation.reset(0)
        vehicles = simulation.demand.vehicles
    out = {}
    for name in suites:
        suite = load_suite(name)
        models = suite.model_index(vehicles["vehicle_class"], vehicles["fuel"], vehicles["model_year"])
        zero = np.zeros(len(models))
        out[name] = float(np.mean(suite.rate_g_per_s(zero, zero, zero, np.asarray(models), 20.0, 50.0)))
    return out


def bootstrap(num, den, rng, draws=2000):
    keys = sorted(set(num) & set(den))
    a = np.array([num[k] for k in keys])
    b = np.array([den[k] for k in keys])
    picks = rng.integers(0, len(keys), size=(draws, len(keys)))
    values = 100 * (1 - a[picks].sum(1) / b[picks].sum(1))
    return 100 * (1 - a.sum() / b.sum()), np.percentile(values, 2.5), np.percentile(values, 97.5)


def main():
    frames = [pl.read_parquet(f"{d}/runs.parquet") for d in sys.argv[1].split(",")]
    runs = pl.concat(frames, how="diagonal_relaxed").filter(~pl.col("failed").fill_null(False))
    runs = runs.with_columns(adoption=pl.col("scenario_key").str.extract(r"/p([0-9.]+)$").cast(pl.Float64))
    runs = runs.unique(subset=["suite", "controller", "scenario_key", "seed"], keep="first")
    rates = idle_rates(runs["suite"].unique().to_list())
    rows = []
    for suite, idle in sorted(rates.items()):
        mine = runs.filter(pl.col("suite") == suite)
        human = mine.filter(pl.col("controller") == "human").select("intersection", "seed", hg=pl.col("co2_g_per_vehicle"),
                                                                      hw=pl.col("upstream_wait_s"))
        for (controller, level), group in sorted(mine.filter(pl.col("controller") != "human").group_by("controller", "adoption"),
                                                 key=lambda item: (str(item[0][0]), item[0][1] or 0)):
            joined = group.join(human, on=["intersection", "seed"]).with_columns(
                gu=pl.col("co2_g_per_vehicle") + idle * (pl.col("upstream_wait_s") - pl.col("hw")))
            if joined["gu"].null_count():
                print(f"{suite} {controller} p={level}: runs without an upstream wait, left out")
                continue
            sums = joined.group_by("intersection").agg(pl.col("co2_g_per_vehicle").sum(), pl.col("hg").sum(), pl.col("gu").sum())
            as_dict = lambda column: dict(zip(sums["intersection"].to_list(), sums[column].to_list()))  # noqa: E731
            e = bootstrap(as_dict("co2_g_per_vehicle"), as_dict("hg"), np.random.default_rng(0))
            eu = bootstrap(as_dict("gu"), as_dict("hg"), np.random.default_rng(0))
            rows.append(dict(suite=suite, idle_g_per_s=round(idle, 3), controller=controller, adoption=level, runs=joined.height,
                             e_pct=round(e[0], 2), e_low=round(e[1], 2), e_high=round(e[2], 2),
                             e_net_pct=round(eu[0], 2), e_net_low=round(eu[1], 2), e_net_high=round(eu[2], 2),
                             wait_s=round(joined["upstream_wait_s"].mean(), 2), wait_human_s=round(joined["hw"].mean(), 2)))
    table = pl.DataFrame(rows)
    pl.Config.set_tbl_rows(100)
    pl.Config.set_tbl_cols(20)
    pl.Config.set_tbl_width_chars(250)
    print(table)
    if len(sys.argv) > 2:
        table.write_csv(sys.argv[2])


if __name__ == "__main__":
    main()
