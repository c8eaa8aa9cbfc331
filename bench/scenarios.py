"""Benchmark: scenario enumeration to a Polars frame and to Parquet, ecorust vs a Python reference.

The workload is the study preset (blocks a + b + c, 160 scenarios per intersection with Fulton
County, GA climate: no snow, so block (b) drops its snow rows) over a synthetic approach table:
6,250 intersections → 1,000,000 scenarios, 62,500 → 10,000,000. The reference is the
straightforward Python way: ``itertools.product`` over the levels into a list of tuples, a Polars
frame, joins for climate and inflow (the inner climate join drops the invalid snow rows), and
the simulation key as a dense rank over the dynamic columns; it produces the same columns as
ecorust (scenario id, levels, key, inflow, temperature, humidity, powertrain shares). Before
timing, ``--check`` (default 16,000 rows) writes both to Parquet and asserts the same content:
equal rows once sorted by the factor levels (Enum vs String compared as text, floats to 1e-12),
``scenario_id`` a permutation of 0..n-1 in both, and the two key numberings a bijection.

Parquet: ecorust writes ``scenarios.parquet`` with its Rust writer (on the ``parquet`` crate: the
level, block and derived columns dictionary-encoded from their level ids, ``scenario_id`` and
``simulation_key`` delta-encoded by the crate's Arrow column writers, one row group per
131,072-row chunk) and ``simulation_keys.parquet``
with Polars. Both sides use the same settings: zstd level 1 pages and column statistics (min,
max, null count) for both files; the reference uses Polars' ``write_parquet`` defaults otherwise.

Every (workload, size) runs in a fresh subprocess so that its peak resident memory (ru_maxrss,
including the interpreter and Polars, about 150 MB) can be reported. Times are the best of
``--repeat`` runs inside that subprocess: wall-clock seconds and process CPU seconds (all threads;
the steadier figure on a shared machine).

    .venv/bin/python bench/scenarios.py                  # 1M and 10M, reference at 1M only
    .venv/bin/python bench/scenarios.py --reference-max 10000000
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PER_INTERSECTION = 160  # study preset without snow: 32 + 64 + 64


def synthetic_table(intersections: int):  # noqa: ANN201
    import numpy as np
    import polars as pl

    rng = np.random.default_rng(0)
    rows = intersections * 4
    num_lane = rng.integers(0, 4, rows)
    num_lane[::4] = np.maximum(num_lane[::4], 1)
    return pl.DataFrame({
        "intersection_id": np.repeat(np.arange(intersections), 4),
        "approach": np.tile(np.array(list("ABCD")), intersections),
        "num_lane": num_lane,
        "lane_length": rng.uniform(50, 750, rows),
        "speed_limit": rng.uniform(8, 20, rows),
        "aadt_per_lane": rng.uniform(500, 15000, rows),
        "signal_time_ratio": rng.uniform(0.2, 0.8, rows),
        "phase_count": rng.integers(1, 3, rows),
    })


def ecorust_run(table, climate, output: Path | None):  # noqa: ANN001, ANN201
    from ecorust.scenarios import enumerate_scenarios

    result = enumerate_scenarios(table, climate=climate, output=output)
    return result.scenario_count, result.keys.height


def reference_run(table, climate, output: Path | None):  # noqa: ANN001, ANN201
    """itertools.product + Polars, the way one would write it without the Rust enumerator."""
    import polars as pl

    penetrations, hours, seasons = (0.1, 0.2, 0.5, 1.0), ("peak", "off_peak"), ("winter", "spring", "summer", "autumn")
    blocks = [
        ("a", penetrations, hours, seasons, ("average",), ("ice",)),
        ("b", penetrations, hours, seasons, ("clear", "rain", "snow"), ("ice",)),
        ("c", penetrations, hours, seasons, ("average",), ("electric", "hybrid")),
    ]
    incoming = table.filter(pl.col("num_lane") > 0)
    aadt = incoming.group_by("intersection_id").agg(
        ((pl.col("aadt_per_lane") * pl.col("num_lane")).sum() / pl.col("num_lane").sum()).alias("aadt"))
    ids = aadt["intersection_id"].sort().to_list()
    rows = []
    for name, *levels in blocks:
        for combination in itertools.product(ids, *levels):
            rows.append((name, *combination))
    frame = pl.DataFrame(rows, orient="row", schema=["block", "intersection_id", "penetration", "hour", "season",
                                                     "weather", "powertrain"])
    frame = frame.join(climate, on=["season", "weather"], how="inner")
    share = pl.when(pl.col("hour") == "peak").then(0.084).otherwise(0.055)
    frame = frame.join(aadt, on="intersection_id").with_columns((pl.col("aadt") * share).alias("inflow_per_lane_vph"))
    mix = pl.DataFrame({"powertrain": ["ice", "hybrid", "electric"], "electric_share": [0.0, 0.0, 1.0],
                        "hybrid_share": [0.0, 1.0, 0.0]})
    frame = frame.join(mix, on="powertrain").drop("aadt").with_row_index("scenario_id")
    dynamic = ["intersection_id", "penetration", "hour"]
    frame = frame.with_columns((pl.struct(dynamic).rank("dense") - 1).alias("simulation_key"))
    keys = frame.group_by("simulation_key").agg(pl.col(dynamic).first(), pl.len().alias("scenario_count"))
    if output is not None:
        # Same compression as ecorust's writer (zstd level 1).
        frame.write_parquet(output / "scenarios.parquet", compression="zstd", compression_level=1)
        keys.write_parquet(output / "simulation_keys.parquet", compression="zstd", compression_level=1)
    return frame.height, keys.height


def check_same_content(rows: int) -> None:
    """Write both to Parquet and assert the same content (see the module docstring)."""
    import numpy as np
    import polars as pl

    from ecorust.datasets import climate_table

    table = synthetic_table(max(1, rows // PER_INTERSECTION))
    climate = climate_table("13121")
    with tempfile.TemporaryDirectory() as ours_dir, tempfile.TemporaryDirectory() as theirs_dir:
        ecorust_run(table, climate, Path(ours_dir))
        reference_run(table, climate, Path(theirs_dir))
        ours = pl.read_parquet(Path(ours_dir) / "scenarios.parquet")
        theirs = pl.read_parquet(Path(theirs_dir) / "scenarios.parquet")
        ours_keys = pl.read_parquet(Path(ours_dir) / "simulation_keys.parquet")
        theirs_keys = pl.read_parquet(Path(theirs_dir) / "simulation_keys.parquet")
    assert set(ours.columns) == set(theirs.columns), (ours.columns, theirs.columns)
    assert ours.height == theirs.height and ours_keys.height == theirs_keys.height
    ours = ours.with_columns(pl.col(pl.Enum).cast(pl.String))
    order = ["block", "intersection_id", "penetration", "hour", "season", "weather", "powertrain"]
    ours, theirs = ours.sort(order), theirs.select(ours.columns).sort(order)
    for name in ours.columns:
        if name == "scenario_id":
            for frame in (ours, theirs):
                assert frame[name].cast(pl.Int64).sort().to_list() == list(range(frame.height))
        elif name == "simulation_key":
            continue  # numbered differently (first appearance vs dense rank): a bijection, below
        elif ours[name].dtype == pl.Float64:
            assert np.allclose(ours[name].to_numpy(), theirs[name].cast(pl.Float64).to_numpy(),
                               rtol=1e-12, atol=0, equal_nan=True), name
        else:
            assert ours[name].equals(theirs[name].cast(ours[name].dtype)), name
    pairs = pl.DataFrame({"ours": ours["simulation_key"], "theirs": theirs["simulation_key"].cast(pl.UInt32)})
    assert pairs.unique().height == ours_keys.height == pairs["ours"].n_unique() == pairs["theirs"].n_unique()


def worker(kind: str, sink: str, rows: int, repeat: int) -> dict[str, float]:
    from ecorust.datasets import climate_table

    table = synthetic_table(rows // PER_INTERSECTION)
    climate = climate_table("13121")
    run = ecorust_run if kind == "ecorust" else reference_run
    best = best_cpu = float("inf")
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as folder:
            start, start_cpu = time.perf_counter(), time.process_time()
            count, keys = run(table, climate, Path(folder) if sink == "parquet" else None)
            best = min(best, time.perf_counter() - start)
            best_cpu = min(best_cpu, time.process_time() - start_cpu)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"seconds": best, "cpu": best_cpu, "rows": count, "keys": keys, "peak_mb": peak_mb}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000_000, 10_000_000])
    parser.add_argument("--reference-max", type=int, default=1_000_000, help="largest size to run the reference at")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--check", type=int, default=16_000, metavar="ROWS",
                        help="rows of the same-content check before timing (0: skip)")
    parser.add_argument("--worker", nargs=3, metavar=("KIND", "SINK", "ROWS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        kind, sink, rows = args.worker
        print(json.dumps(worker(kind, sink, int(rows), args.repeat)))
        return
    if args.check:
        check_same_content(args.check)
        print(f"same content as the reference at {args.check:,} rows (Parquet, both files)")

    def measure(kind: str, sink: str, rows: int) -> dict[str, float]:
        repeat = args.repeat if kind == "ecorust" else 1
        out = subprocess.run([sys.executable, __file__, "--repeat", str(repeat), "--worker", kind, sink, str(rows)],
                             capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    print(f"machine: {os.cpu_count()} cores (shared); best of {args.repeat} for ecorust, 1 run for the reference")
    header = (f"{'workload':<10} {'rows':>11} {'keys':>8} {'ecorust s':>10} {'cpu s':>7} {'peak MB':>8} "
              f"{'reference s':>12} {'cpu s':>7} {'peak MB':>8} {'ratio':>7} {'cpu ratio':>9}")
    print(header)
    print("-" * len(header))
    for rows in args.sizes:
        for sink in ("frame", "parquet"):
            ours = measure("ecorust", sink, rows)
            line = (f"{sink:<10} {int(ours['rows']):>11,} {int(ours['keys']):>8,} {ours['seconds']:>10.3f} "
                    f"{ours['cpu']:>7.3f} {ours['peak_mb']:>8.0f}")
            if rows <= args.reference_max:
                theirs = measure("reference", sink, rows)
                assert theirs["rows"] == ours["rows"] and theirs["keys"] == ours["keys"]
                line += (f" {theirs['seconds']:>12.3f} {theirs['cpu']:>7.3f} {theirs['peak_mb']:>8.0f} "
                         f"{theirs['seconds'] / ours['seconds']:>6.1f}x {theirs['cpu'] / ours['cpu']:>8.1f}x")
            else:
                line += f" {'(not run)':>12}"
            print(line, flush=True)


if __name__ == "__main__":
    main()
