"""``scripts/measure_issue12.py --paired``: the paired difference of two controllers' E, against known answers."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("measure_issue12")


def _runs(values: dict[str, dict[tuple[str, int], float]]) -> pl.DataFrame:
    rows = []
    for controller, cells in values.items():
        level = "1" if controller == "human" else "0.2"
        for (intersection, seed), grams in cells.items():
            rows.append({"suite": "neuralmoves", "controller": controller, "seed": seed, "intersection": intersection,
                         "scenario_key": f"salt-lake-city/{intersection}/peak/p{level}", "co2_g_per_vehicle": grams})
    return pl.DataFrame(rows)


def test_a_constant_saving_is_the_difference_with_a_zero_width_interval(script):
    cells = [(str(i), s) for i in range(4) for s in range(2)]
    runs = _runs({"human": {c: 200.0 for c in cells}, "a": {c: 180.0 for c in cells}, "b": {c: 190.0 for c in cells}})
    row = script.paired_differences(runs, [("a", "b")]).row(0, named=True)
    # E(a) = 10 %, E(b) = 5 %: a − b = +5 points at every resample.
    assert row["difference_points"] == pytest.approx(5.0)
    assert row["low"] == pytest.approx(5.0) and row["high"] == pytest.approx(5.0)
    assert (row["adoption"], row["intersections"], row["runs"]) == (0.2, 4, 8)


def test_only_the_seeds_both_ran_are_paired_and_the_interval_spans_the_intersections(script):
    human = {("0", 0): 100.0, ("0", 1): 100.0, ("1", 0): 100.0, ("1", 1): 100.0}
    # a saves 10 % at intersection 0 and nothing at 1; b saves nothing; b lacks seed 1 of intersection 1.
    a = {("0", 0): 90.0, ("0", 1): 90.0, ("1", 0): 100.0, ("1", 1): 50.0}
    b = {("0", 0): 100.0, ("0", 1): 100.0, ("1", 0): 100.0}
    row = script.paired_differences(_runs({"human": human, "a": a, "b": b}), [("a", "b")]).row(0, named=True)
    # Paired: intersection 0 (2 seeds) and intersection 1 seed 0 only (a's 50 g at seed 1 is left out):
    # 100·((200 + 100) − (180 + 100)) / (200 + 100) = 6.67 points; resampling the two intersections
    # gives 0 (1 twice), 6.67 (one each) or 10 (0 twice).
    assert row["difference_points"] == pytest.approx(100 * 20 / 300)
    assert row["runs"] == 3
    assert row["low"] == pytest.approx(0.0) and row["high"] == pytest.approx(10.0)


def test_e_net_of_the_upstream_wait_charges_the_extra_wait_at_idle(script):
    # Human 200 g/veh and 30 s upstream; the controller 180 g/veh (E = 10 %) but 40 s upstream, at
    # 1 g/s idle: 1 − (180 + 10) / 200 = 5 %, at every resample. With the human's wait it is E itself.
    cells = [(str(i), s) for i in range(4) for s in range(2)]
    runs = _runs({"human": {c: 200.0 for c in cells}, "a": {c: 180.0 for c in cells}}).with_columns(
        upstream_wait_s=pl.when(pl.col("controller") == "human").then(30.0).otherwise(40.0), idle_g_per_s=pl.lit(1.0))
    human, group = (runs.filter(pl.col("controller") == name) for name in ("human", "a"))
    rng = np.random.default_rng(0)
    net = script.net_of_wait(group, human, rng)
    assert net["e_net_pct"] == pytest.approx(5.0) and net["e_net_low"] == pytest.approx(5.0)
    assert net["e_net_high"] == pytest.approx(5.0)
    same = script.net_of_wait(group.with_columns(upstream_wait_s=pl.lit(30.0)), human, rng)
    assert same["e_net_pct"] == pytest.approx(10.0)
    # Runs measured before the rate was recorded: nothing, not a wrong number.
    assert script.net_of_wait(group.drop("idle_g_per_s"), human.drop("idle_g_per_s"), rng) == {}
    row = script.summarise(runs, pl.DataFrame()).filter(pl.col("controller") == "a").row(0, named=True)
    assert row["e_pct"] == pytest.approx(10.0) and row["e_net_pct"] == pytest.approx(5.0)


def test_the_zero_shot_choice_skips_a_controller_that_raises_the_upstream_wait(script):
    # `plan` saves 10 % everywhere but adds 10 s of upstream wait at intersection 0 (beyond the paired
    # rule's 1-s floor, with no noise); `glosa` saves 5 % and changes no traffic measure. The choice is
    # glosa at 0 and plan at 1–3: E = 100·(1 − (190 + 3·180) / (4·200)) = 8.75 %, in and out of sample.
    rows = []
    for controller, grams in (("human", 200.0), ("plan", 180.0), ("glosa", 190.0)):
        for intersection in "0123":
            for seed in range(4):
                wait = 20.0 + seed + (10.0 if (controller, intersection) == ("plan", "0") else 0.0)
                rows.append({"suite": "neuralmoves", "controller": controller, "seed": seed, "intersection": intersection,
                             "scenario_key": f"salt-lake-city/{intersection}/peak/p{'1' if controller == 'human' else '1.0'}",
                             "co2_g_per_vehicle": grams, "throughput_vph": 500.0 + seed, "upstream_wait_s": wait})
    runs = pl.DataFrame(rows)
    chosen = script.choose(runs, ["plan", "glosa"]).sort("intersection")
    assert chosen["chosen"].to_list() == ["glosa", "plan", "plan", "plan"]
    row = script.zero_shot(runs, ["plan", "glosa"]).row(0, named=True)
    assert row["e_pct"] == pytest.approx(8.75) and row["e_cross_pct"] == pytest.approx(8.75)
    # Bootstrap over the 4 intersections (E 5 % at 0, 10 % elsewhere): 3 or 4 draws of intersection 0
    # (E ≤ 6.25 %) have probability 5.1 % > 2.5 %, none of it 31.6 %, so the interval is [6.25, 10].
    assert row["e_low"] == pytest.approx(6.25) and row["e_high"] == pytest.approx(10.0)
    assert row["chosen"] == "plan 3, glosa 1"
    # Without glosa the intersection whose only candidate fails falls back to human driving (E 0 there).
    alone = script.zero_shot(runs, ["plan"]).row(0, named=True)
    assert alone["e_pct"] == pytest.approx(7.5) and alone["chosen"] == "plan 3, human 1"
