"""How often vehicles change lanes on the modeled approaches, and why (issue 13, session 23).

One run per intersection of ``plan`` (peak, adoption A, seed 0, 1,500 steps). Every step, for each vehicle on an
approach, its lane is compared with the previous step's on the same edge; a change is counted for the vehicle's
group (controlled or human). Its reason is read from SUMO's lane-change state of the step before (the LC2013 wish
bits: strategic, cooperative, speedGain, keepRight), which libsumo gives per vehicle and direction.

    .venv/bin/python docs/notes/issue-13-session23/lane_changes.py --intersections 0,5,9 --adoption 0.1
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
from collections import Counter

import numpy as np
import polars as pl

from ecorust.control import get_controller
from ecorust.control.plan import PlanController
from ecorust.sumo import dataset_scenario, run

REASONS = {8: "strategic", 16: "cooperative", 32: "speedGain", 64: "keepRight"}  # SUMO LCA_* bits


class Counting(PlanController):
    def __init__(self, settings):  # noqa: ANN001
        super().__init__(settings)
        self.lane: dict[str, tuple[int, int]] = {}
        self.wish: dict[str, int] = {}
        self.changes: Counter = Counter()
        self.vehicle_steps: Counter = Counter()

    def act(self, observations, vehicle_ids):  # noqa: ANN001
        if self._simulation is not None:
            import libsumo
            state = self._simulation.step_arrays()
            controlled = set(vehicle_ids)
            for row in np.flatnonzero(state.role == 0):
                vehicle = state.vehicle_ids[row]
                group = "controlled" if vehicle in controlled else "human"
                key = int(state.lane_key[row])
                edge = key // 16
                before = self.lane.get(vehicle)
                self.vehicle_steps[group] += 1
                if before is not None and before[0] == edge and before[1] != key:
                    wish = self.wish.get(vehicle, 0)
                    reason = next((name for bit, name in REASONS.items() if wish & bit), "none")
                    self.changes[(group, reason)] += 1
                self.lane[vehicle] = (edge, key)
                wish = 0
                for direction in (1, -1):
                    wish |= libsumo.vehicle.getLaneChangeState(vehicle, direction)[1]
                self.wish[vehicle] = wish
        return super().act(observations, vehicle_ids)


def one(arguments: tuple[str, float, str]) -> list[dict]:
    intersection, adoption, spec = arguments
    scenario = dataset_scenario("salt-lake-city", intersection, hour="peak", penetration=adoption, horizon_steps=1500)
    counter = Counting(get_controller(spec).settings)
    run(scenario, counter, 0, safety=False, score_emissions=False)
    rows = [{"intersection": intersection, "group": g, "reason": r, "changes": n} for (g, r), n in counter.changes.items()]
    rows += [{"intersection": intersection, "group": g, "reason": "vehicle-steps", "changes": n}
             for g, n in counter.vehicle_steps.items()]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--intersections", default="0,5,9")
    parser.add_argument("--adoption", type=float, default=0.1)
    parser.add_argument("--controller", default="plan")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    tasks = [(i, args.adoption, args.controller) for i in args.intersections.split(",")]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = [row for part in pool.map(one, tasks, chunksize=1) for row in part]
    table = pl.DataFrame(rows).group_by("group", "reason").agg(pl.col("changes").sum()).sort("group", "reason")
    steps = dict(table.filter(pl.col("reason") == "vehicle-steps").select("group", "changes").iter_rows())
    table = table.with_columns(pl.struct("group", "changes").map_elements(
        lambda s: 3600 * 2 * s["changes"] / steps[s["group"]], return_dtype=pl.Float64).alias("per_vehicle_hour"))
    with pl.Config(tbl_rows=-1):
        print(table)


if __name__ == "__main__":
    main()
