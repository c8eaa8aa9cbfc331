"""Benchmark of emission scoring: ecorust (exact, lut) vs batched torch vs per-call neuralmoves.

Workload: ``--steps`` vehicle-steps (default 10 million) of synthetic signalized-approach
trajectories (``ecorust.emissions.demo``: cruise, brake, idle at red, launch; fleet mix
``FLEET_MIX`` with gasoline/diesel/hybrid/electric cars, trucks and buses, model years
2009–2019), scored with the neuralmoves suite under one condition (20 °C, 50 %).

- ecorust: ``Suite.score`` end to end (polars frame in, polars frame out, vehicle → model
  resolution included), ``exact`` and ``lut`` (cold: tables built in the call; warm: cached),
  with 1 and 2 threads.
- torch (batched): the same float32 MLPs as ``torch.nn.functional.linear``/``tanh`` on the CPU,
  rows grouped by model (grouping excluded from the time, input assembly included), chunks of
  2^20 rows, idle floor applied; ``torch.set_num_threads`` 1 and 2.
- per-call: ``neuralmoves.estimate_running_co2`` one sample at a time (its public API), on a
  subsample of ``--per-call`` rows.

Run: ``.venv/bin/python bench/emission_scoring.py [--steps 10000000]``. Prints a table of
samples/second and ratios; never asserts a time.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import polars as pl

NEURALMOVES_NAMES = {11: "Motorcycles", 21: "Passenger Car", 31: "Passenger Truck", 32: "Light Commercial Truck",
                     42: "Transit Bus"}


def workload(steps: int, seed: int) -> pl.DataFrame:
    from ecorust.emissions.demo import synthetic_trajectories

    # About 110 steps per vehicle; generate in blocks and cut to the exact size.
    frames, rows, block = [], 0, 0
    while rows < steps:
        frame = synthetic_trajectories(vehicles=5000, seed=seed + block, scenarios=1)
        frames.append(frame.with_columns(scenario_key=pl.lit(f"bench-{block}")))
        rows += frame.height
        block += 1
    return pl.concat(frames).head(steps)


def timed(function) -> tuple[float, float]:
    """Wall and process CPU seconds (all threads) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    function()
    return time.perf_counter() - wall, time.process_time() - cpu


def best_of(function, repeats: int) -> tuple[float, float]:
    runs = [timed(function) for _ in range(repeats)]
    return min(run[0] for run in runs), min(run[1] for run in runs)


def torch_batched(suite, frame: pl.DataFrame, threads: int) -> tuple[float, float, np.ndarray]:
    import torch

    torch.set_num_threads(threads)
    index = suite.model_index(frame["vehicle_class"], frame["fuel"], frame["model_year"])
    speed, accel, grade = (frame[name].to_numpy() for name in ("speed", "accel", "grade"))
    order = np.argsort(index, kind="stable")
    models, starts = np.unique(index[order], return_index=True)
    bounds = [*starts.tolist(), len(order)]
    weights = [[(torch.from_numpy(layer.weight), torch.from_numpy(layer.bias), layer.activation) for layer in model.layers]
               for model in suite.spec.models]
    floors = [model.idle_floor_g_per_s for model in suite.spec.models]
    output = np.zeros(len(index), dtype=np.float64)
    start, cpu = time.perf_counter(), time.process_time()
    with torch.no_grad():
        for position, model in enumerate(models):
            if model < 0:
                continue
            rows_all = order[bounds[position]:bounds[position + 1]]
            for chunk in range(0, len(rows_all), 1 << 20):
                rows = rows_all[chunk:chunk + (1 << 20)]
                inputs = np.empty((len(rows), 5), dtype=np.float32)
                inputs[:, 0] = 20.0
                inputs[:, 1] = 50.0
                inputs[:, 2] = speed[rows]
                inputs[:, 3] = accel[rows]
                inputs[:, 4] = grade[rows]
                values = torch.from_numpy(inputs)
                for weight, bias, activation in weights[model]:
                    values = torch.nn.functional.linear(values, weight, bias)
                    if activation == "tanh":
                        values = torch.tanh(values)
                output[rows] = np.maximum(values.numpy()[:, 0], floors[model]) * 0.5
    return time.perf_counter() - start, time.process_time() - cpu, output


def per_call(frame: pl.DataFrame, rows: int) -> tuple[float, float]:
    import neuralmoves

    sample = frame.head(rows).filter(pl.col("fuel") != "electric")
    start, cpu = time.perf_counter(), time.process_time()
    for row in sample.iter_rows(named=True):
        fuel = "gas" if row["fuel"] == "hybrid" else row["fuel"]
        neuralmoves.estimate_running_co2(row["speed"], row["accel"], row["grade"], 20.0, 50.0,
                                         model_year=row["model_year"],
                                         source_type=NEURALMOVES_NAMES[row["vehicle_class"]], fuel_type=fuel)
    return sample.height / (time.perf_counter() - start), sample.height / (time.process_time() - cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000_000, help="vehicle-steps (default 10 million)")
    parser.add_argument("--per-call", type=int, default=300, help="rows for the per-call neuralmoves path")
    parser.add_argument("--repeats", type=int, default=2, help="timings per configuration (best kept)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--check-lut", action="store_true",
                        help="also check that lut equals rounding then exact on the whole workload")
    args = parser.parse_args()

    from ecorust.emissions import load_suite

    suite = load_suite("neuralmoves")
    started = time.perf_counter()
    frame = workload(args.steps, args.seed)
    print(f"workload: {frame.height:,} vehicle-steps, {frame.select('scenario_key', 'vehicle_id').n_unique():,} vehicles, "
          f"{(frame['speed'] == 0).mean():.0%} idle steps, {frame['speed'].n_chunks()} Arrow chunks per column "
          f"(as pl.concat leaves them), generated in {time.perf_counter() - started:.1f} s")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs visible, "
          f"load average {os.getloadavg()[0]:.1f}")

    # (path, threads, samples per wall second, samples per CPU second)
    results: list[tuple[str, int, float, float]] = []
    rows = frame.height
    for threads in (1, 2):
        wall, cpu = best_of(lambda threads=threads: suite.score(frame, mode="exact", threads=threads), args.repeats)
        results.append(("ecorust exact", threads, rows / wall, rows / cpu))
        suite.clear_lut()
        wall, cpu = timed(lambda threads=threads: suite.score(frame, mode="lut", threads=threads))
        results.append(("ecorust lut, cold cache", threads, rows / wall, rows / cpu))
        wall, cpu = best_of(lambda threads=threads: suite.score(frame, mode="lut", threads=threads), args.repeats)
        results.append(("ecorust lut, warm cache", threads, rows / wall, rows / cpu))
    exact = suite.score(frame, mode="exact", threads=2)["co2_g"].to_numpy()
    torch_rates = {}
    reference = None
    for threads in (1, 2):
        wall, cpu, reference = torch_batched(suite, frame, threads)
        torch_rates[threads] = (rows / wall, rows / cpu)
        results.append(("torch batched", threads, rows / wall, rows / cpu))
    difference = np.abs(exact - reference).max() / np.abs(reference).max()
    if args.check_lut:
        bins = suite.spec.lut_bins
        rounded = frame.with_columns(
            pl.Series(name, np.round(frame[name].to_numpy() / bins[name]) * bins[name])
            for name in ("speed", "accel", "grade")
        )
        lut = suite.score(frame, mode="lut", threads=2)["co2_g"].to_numpy()
        mismatches = int((lut != suite.score(rounded, mode="exact", threads=2)["co2_g"].to_numpy()).sum())
        print(f"lut vs rounding then exact: {mismatches} mismatching rows of {rows:,}")
    call_wall, call_cpu = per_call(frame, args.per_call)
    results.append((f"neuralmoves.estimate_running_co2 per call ({args.per_call} rows)", 1, call_wall, call_cpu))

    print()
    print("| path | threads | samples/s (wall) | samples/CPU-s | × torch, wall (same threads) | × torch, CPU | × per-call, wall |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, threads, wall_rate, cpu_rate in results:
        torch_wall, torch_cpu = torch_rates[threads]
        versus = "–" if "per call" in name else f"{wall_rate / torch_wall:.1f}"
        versus_cpu = "–" if "per call" in name else f"{cpu_rate / torch_cpu:.1f}"
        print(f"| {name} | {threads} | {wall_rate:,.0f} | {cpu_rate:,.0f} | {versus} | {versus_cpu} | "
              f"{wall_rate / call_wall:,.0f} |")
    print(f"\nexact vs torch: max |difference| = {difference:.1e} of the largest grams value; "
          f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
