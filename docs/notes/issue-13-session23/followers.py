"""Where the benefit at partial adoption goes: controlled vehicles, their human followers, the others.

For each Salt Lake City intersection and seed, the same scenario (peak, adoption A) runs once with
``human`` and once with ``plan`` (or the spec given). Every vehicle that completed the modeled approaches in both
runs is matched by id (same seed: same demand) and put in one group by what happened in the ``plan`` run:

- ``controlled``: an eco vehicle (driven by the controller);
- ``behind k``: a human that drove, for at least ``--follow`` seconds on the approach, with a controlled vehicle
  at most k places ahead of it in its lane (k = 1: directly behind; read every step from the simulation's own
  state, as ``plan`` reads it), and not that long at fewer places;
- ``other``: every other human (no controlled vehicle within ``--depth`` places ahead for that long).

Printed per group: vehicles, mean CO2 in the human run and in the controlled run (neuralmoves and ``study``), the
saving per vehicle, and the group's share of the total saving.

    .venv/bin/python docs/notes/issue-13-session23/followers.py --intersections 0,5,10 --seeds 0 --out DIR
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
from collections import defaultdict
from pathlib import Path

import numpy as np
import polars as pl

from ecorust.control import get_controller
from ecorust.control.plan import PlanController, _leaders
from ecorust.sumo import run
from ecorust.sumo.ceiling import vehicle_co2
from ecorust.sumo.scenario import dataset_scenario

STEP_S = 0.5


class Recording(PlanController):
    """``plan`` that also records, every step, which approach vehicle drives behind which."""

    def __init__(self, settings):  # noqa: ANN001
        super().__init__(settings)
        self.depth = 8
        self.behind: dict[str, np.ndarray] = defaultdict(lambda: np.zeros(self.depth + 1, np.int64))

    def act(self, observations, vehicle_ids):  # noqa: ANN001
        if self._simulation is not None:
            state = self._simulation.step_arrays()
            rows = np.flatnonzero(state.role == 0)
            if len(rows):
                ids = [state.vehicle_ids[row] for row in rows]
                controlled = set(vehicle_ids)
                leader = _leaders(np.asarray(state.lane_key)[rows], np.asarray(state.distance_to_stop_m)[rows])
                for position, vehicle in enumerate(ids):
                    if vehicle in controlled:
                        continue
                    ahead, places = leader[position], 1
                    while ahead >= 0 and places <= self.depth:
                        if ids[ahead] in controlled:
                            self.behind[vehicle][places] += 1
                            break
                        ahead, places = leader[ahead], places + 1
        return super().act(observations, vehicle_ids)


def one(arguments: tuple[str, int, float, str, float, str]) -> pl.DataFrame:
    intersection, seed, adoption, spec, follow_s, hour = arguments
    scenario = dataset_scenario("salt-lake-city", intersection, hour=hour, penetration=adoption, horizon_steps=1500)
    human = run(scenario, "human", seed, safety=False, score_emissions=False)
    settings = get_controller(spec).settings
    recorder = Recording(settings)
    controlled = run(scenario, recorder, seed, safety=False, score_emissions=False)
    frames = []
    for label, result in (("human", human), ("controlled", controlled)):
        co2 = vehicle_co2(result, ["neuralmoves", "study"])
        frames.append(co2.group_by("suite", "vehicle_id").agg(pl.col("co2_g").mean()).rename({"co2_g": label}))
    both = frames[0].join(frames[1], on=["suite", "vehicle_id"], how="inner")
    eco = controlled.vehicles.select(pl.col("vehicle_id").cast(pl.String), pl.col("eco"))
    need = int(round(follow_s / STEP_S))
    group = {}
    for vehicle, steps in recorder.behind.items():
        reached = np.flatnonzero(np.cumsum(steps) >= need)
        if len(reached):
            group[vehicle] = f"behind {int(reached[0])}"
    labels = pl.DataFrame({"vehicle_id": list(group), "place": list(group.values())},
                          schema={"vehicle_id": pl.String, "place": pl.String})
    both = both.join(eco, on="vehicle_id", how="left").join(labels, on="vehicle_id", how="left").with_columns(
        pl.when(pl.col("eco")).then(pl.lit("controlled"))
        .when(pl.col("place").is_not_null()).then(pl.col("place"))
        .otherwise(pl.lit("other")).alias("group"),
        pl.lit(intersection).alias("intersection"), pl.lit(seed).alias("seed"))
    return both


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--intersections", default="0,5,10,15,20,25,30,35")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--adoption", type=float, default=0.1)
    parser.add_argument("--controller", default="plan")
    parser.add_argument("--follow", type=float, default=10.0, help="seconds behind a controlled vehicle")
    parser.add_argument("--hour", default="peak")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    tasks = [(i, s, args.adoption, args.controller, args.follow, args.hour)
             for i in args.intersections.split(",") for s in range(args.seeds)]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        frames = pool.map(one, tasks, chunksize=1)
    table = pl.concat(frames)
    args.out.mkdir(parents=True, exist_ok=True)
    table.write_parquet(args.out / "vehicles.parquet")
    for suite in ("neuralmoves", "study"):
        part = table.filter(pl.col("suite") == suite)
        total = float((part["human"] - part["controlled"]).sum())
        summary = part.group_by("group").agg(
            pl.len().alias("vehicles"), pl.col("human").mean().alias("human_g"),
            pl.col("controlled").mean().alias("controlled_g"),
            ((pl.col("human") - pl.col("controlled")).sum()).alias("saving_g")).with_columns(
            (1 - pl.col("controlled_g") / pl.col("human_g")).mul(100).alias("cut_pct"),
            (pl.col("saving_g") / total * 100).alias("share_of_saving_pct"),
            (pl.col("vehicles") / part.height * 100).alias("share_of_vehicles_pct")).sort("group")
        print(f"\n{suite}: matched vehicles {part.height}, total cut "
              f"{100 * total / float(part['human'].sum()):.2f} %")
        with pl.Config(tbl_width_chars=200, tbl_cols=-1):
            print(summary)


if __name__ == "__main__":
    main()
