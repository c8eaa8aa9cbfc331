"""Controller ``plan``: the DP against analytic cases, red lights, determinism, ``policy:auto``."""

from __future__ import annotations

import logging

import numpy as np
import polars as pl
import pytest

from ecorust.control import FEATURES, get_controller
from ecorust.control.plan import PlanController, PlanSettings, parse_plan, plan_single
from ecorust.emissions import load_suite
from ecorust.exceptions import ConfigError, DataError

_F = {name: index for index, name in enumerate(FEATURES)}


@pytest.fixture(scope="module")
def car():
    suite = load_suite("neuralmoves")
    return suite, int(suite.model_index([21], ["gas"], [2015])[0])


def test_plan_constant_speed_arrival_at_green_onset(car):
    # 300 m at 10 m/s, the green opens in 30 s, road limit 14 m/s: holding 10 m/s arrives at the
    # onset (the analytic answer); the plan crosses at the onset and never far from 10 m/s.
    suite, model = car
    plan = plan_single(suite, model, 300.0, 10.0, 14.0, 30.0)
    assert plan["kind"] == "glide"
    assert 30.0 - 1e-6 <= plan["arrival_s"] <= 31.5
    approach = plan["speed_mps"][plan["distance_m"] >= 0]
    assert np.abs(approach - 10.0).max() <= 1.5, approach


def test_plan_free_road_keeps_the_limit(car):
    suite, model = car
    plan = plan_single(suite, model, 300.0, 14.0, 14.0, 0.0)
    assert plan["kind"] == "free"
    assert abs(plan["arrival_s"] - 300.0 / 14.0) < 1.0


def test_plan_stops_when_it_is_cheaper(car):
    # 80 m before the line at 10 m/s with 40 s to wait: a glide exists (2 m/s on average, which
    # neuralmoves prices at about twice idle) but stopping cleanly is cheaper, and is chosen.
    suite, model = car
    stop = plan_single(suite, model, 80.0, 10.0, 14.0, 40.0)
    glide = plan_single(suite, model, 80.0, 10.0, 14.0, 40.0, settings=PlanSettings(allow_stop=0.0))
    assert stop["kind"] == "stop"
    assert stop["speed_mps"].min() == 0.0
    assert stop["arrival_s"] >= 40.0 - 1e-6
    assert glide["kind"] != "stop"
    assert stop["co2_g"] < glide["co2_g"]


@pytest.mark.parametrize(("distance", "speed", "earliest"), [(200.0, 14.0, 25.0), (120.0, 8.0, 40.0), (60.0, 3.0, 10.0), (500.0, 14.0, 70.0)])
def test_plan_never_crosses_before_the_window(car, distance, speed, earliest):
    suite, model = car
    assert plan_single(suite, model, distance, speed, 14.0, earliest)["arrival_s"] >= earliest - 1e-6


@pytest.mark.parametrize(("distance", "speed", "earliest"), [(300.0, 10.0, 30.0), (200.0, 14.0, 25.0), (120.0, 8.0, 40.0)])
def test_a_speed_tube_plans_about_as_the_whole_fine_grid(car, distance, speed, earliest):
    # The tube restricts only the timed DP's speeds (and adds the coarse glide as a candidate):
    # it crosses inside the window, and its glide costs less than the default 1-m/s grid's
    # (5–11 % above the whole 0.25-m/s grid's on these cases) and within 3 % of the whole grid's.
    # The +10 g stop penalty (the default before session 22) keeps these cases glides, so that the
    # glides of the grids are what is compared (with −10 g the 200-m case stops on the whole grid).
    suite, model = car
    latest = earliest + 20.0
    whole = plan_single(suite, model, distance, speed, 14.0, earliest, latest_s=latest,
                        settings=PlanSettings(speed_step=0.25, stop_penalty=10.0))
    coarse = plan_single(suite, model, distance, speed, 14.0, earliest, latest_s=latest, settings=PlanSettings(stop_penalty=10.0))
    assert whole["kind"] == coarse["kind"] == "glide"
    for width in (1.0, 2.0, 100.0):
        tube = plan_single(suite, model, distance, speed, 14.0, earliest, latest_s=latest,
                           settings=PlanSettings(speed_step=0.25, tube=width, stop_penalty=10.0))
        assert tube["kind"] == "glide"
        assert earliest - 1e-6 <= tube["arrival_s"] <= latest + 1e-6
        assert tube["co2_g"] < coarse["co2_g"]
        assert tube["co2_g"] <= 1.03 * whole["co2_g"], (width, tube["co2_g"], whole["co2_g"])


def test_min_stage_sets_the_approach_stage_length(car):
    # 200 m to the line: the default's shortest stage on the 1-m/s grid (7.6 m at 14 m/s) gives
    # the full 20 stages of 10 m; `min_stage=50` gives 200 / 50 = 4 stages of 50 m. The time
    # bins do not enter: a free road (window open now) is the time-free pass.
    suite, model = car
    for settings, stages in ((PlanSettings(), 20), (PlanSettings(min_stage=50.0), 4)):
        plan = plan_single(suite, model, 200.0, 14.0, 14.0, 0.0, settings=settings)
        approach = plan["distance_m"][plan["distance_m"] >= -1e-9]
        assert len(approach) == stages + 1, approach
        np.testing.assert_allclose(-np.diff(approach), 200.0 / stages, rtol=1e-9)
    with pytest.raises(ConfigError):
        plan_single(suite, model, 200.0, 14.0, 14.0, 0.0, settings=PlanSettings(min_stage=0.0))


def test_plan_settings_are_checked():
    assert parse_plan("replan=1,suite=neuralmoves").replan == 1.0
    assert parse_plan("speed_step=0.25,tube=1.5").tube == 1.5
    for bad in ("nope=1", "replan=x", "stages=inf", "tube=-1", "coarse_step=0"):
        with pytest.raises(ConfigError):
            parse_plan(bad)
    with pytest.raises(ConfigError):
        PlanController(PlanSettings(replan=-1.0))


def test_plan_kernel_rejects_bad_tables():
    from ecorust._core import plan_one

    with pytest.raises(DataError):
        plan_one(np.full((3, 3), np.nan), 0.5, -3.0, 0.25, 100.0, 10.0, 14.0, 0.0, np.inf, 14.0, 0.0, 0.0, {})
    with pytest.raises(ConfigError):
        plan_one(np.ones((3, 3)), 0.5, -3.0, 0.25, 100.0, 10.0, 14.0, 0.0, np.inf, 14.0, 0.0, 0.0, {"nope": 1.0})


def _three_legs(key, length_m, limit_mps, inflow, cross_inflow, ratio, cross_ratio, penetration=1.0, steps=240):
    """A T of single-lane legs: A and C opposite (``inflow`` veh/h, green share ``ratio``), B across."""
    from ecorust.sumo import Leg, Scenario
    from ecorust.sumo.signal import default_plan

    legs = (
        Leg("A", 1, 1, length_m, limit_mps, inflow_vph_per_lane=inflow, signal_time_ratio=ratio),
        Leg("B", 1, 1, length_m, limit_mps, angle_deg=90.0, inflow_vph_per_lane=cross_inflow, signal_time_ratio=cross_ratio),
        Leg("C", 1, 1, length_m, limit_mps, angle_deg=180.0, inflow_vph_per_lane=inflow, signal_time_ratio=ratio),
    )
    return Scenario(key, legs, default_plan(legs), penetration=penetration, horizon_steps=steps)


def _scenario(penetration=1.0, steps=240):
    return _three_legs("plan-test", 250.0, 13.9, 500.0, 300.0, 0.4, 0.4, penetration, steps)


def _drive(controller_spec, scenario, seed=0):
    """Run with per-step checks: red-light crossings of controlled vehicles (independent of SUMO)."""
    from ecorust.sumo.simulation import Simulation

    controller = get_controller(controller_spec)
    violations = 0
    controlled_steps = 0
    with Simulation(scenario, controller, safety=False) as simulation:
        simulation.reset(seed)
        red_before: dict[str, bool] = {}
        while not simulation.done:
            observation = simulation.observations()
            values = observation.values
            for row, vehicle_id in enumerate(observation.vehicle_ids):
                in_junction = values[row, _F["loc_junction"]] > 0.5
                if in_junction and red_before.get(vehicle_id, False):
                    violations += 1
            red_before = {
                vehicle_id: bool(values[row, _F["loc_approaching"]] > 0.5 and values[row, _F["signal_red"]] > 0.5)
                for row, vehicle_id in enumerate(observation.vehicle_ids)
            }
            actions = controller.act(values, observation.vehicle_ids) if len(observation) else None
            if actions is not None:
                controlled_steps += int(np.isfinite(actions).sum())
            simulation.step(actions)
        result = simulation.finish(score_emissions=False)
    return result, violations, controlled_steps


def test_plan_in_sumo_no_red_light_violation_and_deterministic():
    scenario = _scenario()
    first, violations, controlled = _drive("plan", scenario)
    second, _, _ = _drive("plan", scenario)
    assert controlled > 100
    assert violations == 0
    assert first.trajectories.height > 0
    assert first.trajectories.equals(second.trajectories)


def _longest_green_stand(controller_spec, scenario, seed=0):
    """Longest time (s) a controlled vehicle stood within 3 m of the stop line while its signal
    showed green, and the vehicles that left the modelled network (read from the observations and
    SUMO's arrivals, not from the planner)."""
    from ecorust.control.observation import LANE_LENGTH_SCALE_M
    from ecorust.sumo.simulation import Simulation

    controller = get_controller(controller_spec)
    standing: dict[str, float] = {}
    longest = 0.0
    with Simulation(scenario, controller, safety=False) as simulation:
        simulation.reset(seed)
        while not simulation.done:
            observation = simulation.observations()
            values = observation.values
            now = {}
            for row, vehicle_id in enumerate(observation.vehicle_ids):
                at_line = (values[row, _F["loc_approaching"]] > 0.5
                           and values[row, _F["distance_to_stop"]] * LANE_LENGTH_SCALE_M < 3.0)
                stands = values[row, _F["speed"]] * values[row, _F["speed_limit"]] * 30.0 < 0.5
                if at_line and stands and values[row, _F["signal_green"]] > 0.5:
                    now[vehicle_id] = standing.get(vehicle_id, 0.0) + scenario.step_s
                    longest = max(longest, now[vehicle_id])
            standing = now
            simulation.step(controller.act(values, observation.vehicle_ids) if len(observation) else None)
        result = simulation.finish(score_emissions=False)
    return longest, result.metrics["vehicles_arrived"]


def test_plan_starts_from_the_line_of_a_20_mph_approach():
    # On 8.94-m/s (20 mph) approaches the 1-m/s grid's departure was infeasible from every line
    # speed but the limit's, and a vehicle that SUMO had stopped at the line planned to stay there
    # for ever (SLC intersection 19: −71 % throughput at 100 % adoption). Independent check: no
    # controlled vehicle stands at the line on green longer than a start-up, and as many vehicles
    # leave as with human drivers, within 10 %.
    from ecorust.sumo import run

    scenario = _three_legs("plan-20mph", 250.0, 8.9408, 600.0, 400.0, 0.5, 0.4, steps=600)
    longest, arrived = _longest_green_stand("plan", scenario)
    arrived_human = run(scenario, "human", 0, safety=False, score_emissions=False).metrics["vehicles_arrived"]
    assert longest <= 10.0, longest
    assert arrived >= 0.9 * arrived_human, (arrived, arrived_human)


def test_creep_hold_rule_on_known_cases():
    # One lane, stop line at 0 m; every vehicle is controlled and its plan asks for +1 m/s².
    # Rows: 0 the head (no vehicle ahead), 1 creeping at 1 m/s 1.5 m of free space behind it
    # (holds: comes to rest in one step), 2 at 1 m/s 1.5 m behind row 1 but within 60 m of the
    # lane start (never holds there), 3 far behind row 2 (free space > creep_close: follows its
    # plan). A second call after row 0 starts off at 2 m/s² releases row 1.
    from types import SimpleNamespace

    from ecorust.control.observation import StepArrays

    controller = PlanController(parse_plan("creep_gap=20,creep_start=0.5,creep_mps=3,creep_entry=60"))
    controller._simulation = SimpleNamespace(time_s=10.0, scenario=SimpleNamespace(step_s=0.5))
    controller._previous, controller._holding, controller._min_gap = {}, set(), np.full(4, 2.5)
    distance = np.array([5.0, 14.0, 23.0, 80.0])

    def state(head_speed):
        n = len(distance)
        return StepArrays(
            vehicle_ids=[f"v{k}" for k in range(n)], index=np.arange(n), speed_mps=np.array([head_speed, 1.0, 1.0, 1.0]),
            position_m=np.array([300.0, 291.0, 40.0, 225.0]) - 0.0, length_m=np.full(n, 5.0), lane_key=np.zeros(n, np.int64),
            lane_index=np.zeros(n, np.int64), lane_count=np.ones(n, np.int64), role=np.zeros(n, np.int64),
            distance_to_stop_m=distance, signals=np.zeros(n, np.int64), speed_limit_mps=np.full(n, 13.9),
        )

    rows = np.arange(4)
    speed = np.array([0.2, 1.0, 1.0, 1.0])
    plan_accel = np.ones(4)
    first = controller._no_creep(state(0.2), rows, rows, speed, plan_accel)
    assert first.tolist() == [1.0, -2.0, 1.0, 1.0]
    controller._simulation.time_s = 10.5
    second = controller._no_creep(state(1.2), rows, rows, speed, plan_accel)
    assert second.tolist() == [1.0, 1.0, 1.0, 1.0]


def _creeping(controller_spec, scenario, seed=0):
    """Seconds controlled vehicles spent creeping (0.5–3 m/s) close behind a slow vehicle that is
    not starting off, more than 60 m from the start of their lane, read from SUMO's state (not from
    the planner), and the vehicles that left the network."""
    from ecorust.sumo.simulation import Simulation

    controller = get_controller(controller_spec)
    creeping = 0.0
    previous: dict[int, float] = {}
    with Simulation(scenario, controller, safety=False) as simulation:
        simulation.reset(seed)
        while not simulation.done:
            observation = simulation.observations()
            state = simulation.step_arrays()
            on = np.flatnonzero(state.role == 0)
            speed = {int(state.index[k]): float(state.speed_mps[k]) for k in on}
            controlled = set(observation.vehicle_ids)
            for k in on:
                if (state.vehicle_ids[k] not in controlled or not 0.5 <= state.speed_mps[k] < 3.0
                        or state.position_m[k] < 60.0):
                    continue
                ahead = on[(state.lane_key[on] == state.lane_key[k]) & (state.distance_to_stop_m[on] < state.distance_to_stop_m[k])]
                if len(ahead) == 0:
                    continue
                leader = ahead[np.argmax(state.distance_to_stop_m[ahead])]
                slow = state.speed_mps[leader] < 3.0
                starting = state.speed_mps[leader] - previous.get(int(state.index[leader]), np.inf) >= 0.5 * scenario.step_s
                close = state.distance_to_stop_m[k] - state.distance_to_stop_m[leader] < 7.5 + 10.0
                if slow and close and not starting:
                    creeping += scenario.step_s
            previous = speed
            simulation.step(controller.act(observation.values, observation.vehicle_ids) if len(observation) else None)
        result = simulation.finish(score_emissions=False)
    return creeping, result.metrics["vehicles_arrived"]


def test_plan_stands_instead_of_creeping_behind_a_slow_queue():
    # An oversaturated single-lane approach: the queue behind the line creeps. With `creep_gap`, a
    # controlled vehicle close behind a slow vehicle that is not starting off stands instead of
    # creeping (under neuralmoves creeping at 1 m/s costs about twice idling), except near the
    # start of its lane. Independent check, from SUMO's state: the seconds spent creeping in that
    # situation away from the lane start fall by at least half, and as many vehicles leave,
    # within 5 %.
    scenario = _three_legs("plan-creep", 300.0, 13.9, 900.0, 400.0, 0.35, 0.35, steps=600)
    creep_without, arrived_without = _creeping("plan", scenario)
    creep_with, arrived_with = _creeping("plan:creep_gap=20", scenario)
    assert creep_without > 60.0, creep_without
    assert creep_with <= 0.5 * creep_without, (creep_with, creep_without)
    assert arrived_with >= 0.95 * arrived_without, (arrived_with, arrived_without)


def test_policy_auto_never_falls_back_to_human(caplog, tmp_path):
    # An empty policy set (no selection.json): every partition is driven by `plan`, one log line each.
    from ecorust.rl import controller as rl_controller

    rl_controller._PLAN_LOGGED.clear()
    scenario = _scenario(steps=160)
    with caplog.at_level(logging.INFO, logger="ecorust.rl.controller"):
        _, violations, controlled = _drive(f"policy:auto@{tmp_path}", scenario)
    assert violations == 0
    assert controlled > 50
    lines = [record for record in caplog.records if "using `plan`" in record.getMessage()]
    assert len(lines) == 1


def test_shipped_selection_is_read(tmp_path):
    from ecorust.rl.controller import shipped_partitions

    assert shipped_partitions(tmp_path) == {"pi1": [], "pi2": []}
    (tmp_path / "selection.json").write_text('{"pi1": ["adoption100-lanes1-phases1"]}')
    assert shipped_partitions(tmp_path)["pi1"] == ["adoption100-lanes1-phases1"]
    (tmp_path / "selection.json").write_text("[1, 2]")
    with pytest.raises(ConfigError):
        shipped_partitions(tmp_path)


def test_control_package_does_not_import_rl():
    import subprocess
    import sys

    code = "import sys, ecorust.control as c; c.get_controller('plan'); print('ecorust.rl' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]


def test_a_run_is_labelled_by_the_controller_spec_it_was_asked_for():
    # Two settings of one controller must stay apart in every table keyed by controller.
    from ecorust.sumo import Leg, Scenario, run
    from ecorust.sumo.signal import default_plan

    legs = (Leg("A", 1, 1, 150.0, 13.9, inflow_vph_per_lane=300.0),
            Leg("C", 1, 1, 150.0, 13.9, angle_deg=180.0, inflow_vph_per_lane=300.0))
    scenario = Scenario("label", legs, default_plan(legs), horizon_steps=120, penetration=1.0)
    result = run(scenario, "plan:speed_step=0.5", seed=0, safety=False, score_emissions=False)
    assert result.controller == "plan:speed_step=0.5"
    assert run(scenario, "human", seed=0, safety=False, score_emissions=False).controller == "human"


def _option_is_safe_deterministic_and_acts(spec, without, scenario, min_controlled):
    """``spec`` in SUMO: no red-light crossing, the same trajectories for the same seed, and other
    trajectories than ``without`` (else the option is inert)."""
    first, violations, controlled = _drive(spec, scenario)
    second, _, _ = _drive(spec, scenario)
    alone, _, _ = _drive(without, scenario)
    assert controlled > min_controlled and violations == 0
    assert first.trajectories.equals(second.trajectories)
    assert not first.trajectories.equals(alone.trajectories)


def test_plan_with_followers_in_sumo_is_safe_deterministic_and_acts():
    # The platoon option at partial adoption: the followers' cost changes some choices.
    _option_is_safe_deterministic_and_acts("plan:followers=1", "plan", _scenario(penetration=0.3), 20)


def test_cooperative_plan_in_sumo_is_safe_deterministic_and_acts():
    # At full adoption the planned crossings of the controlled vehicles ahead replace the queue
    # model's prediction for them (the default), against the queue model alone.
    _option_is_safe_deterministic_and_acts("plan:leader_release=1", "plan:cooperative=0", _scenario(), 100)


def test_plan_with_a_speed_tube_in_sumo_is_safe_deterministic_and_acts():
    # The tube (coarse 1-m/s pass, then the 0.5-m/s grid within ±1 m/s of it) against the whole
    # 0.5-m/s grid.
    _option_is_safe_deterministic_and_acts("plan:speed_step=0.5,tube=1", "plan:speed_step=0.5", _scenario(), 100)


def test_plan_with_a_free_entry_in_sumo_is_safe_deterministic_and_acts():
    # No slowing for the plan within 100 m of the lane start (the 250-m approaches of `_scenario`).
    _option_is_safe_deterministic_and_acts("plan:entry_free=100", "plan", _scenario(), 100)


def test_glosa_settings_reach_sumo_and_bad_ones_are_refused():
    from ecorust.control import GlosaController

    controller = get_controller("glosa:max_speedfactor=1.0,min_speed=4")
    assert isinstance(controller, GlosaController)
    assert controller.sumo_options() == ["--device.glosa.max-speedfactor", "1", "--device.glosa.min-speed", "4"]
    assert get_controller("glosa").sumo_options() == []
    with pytest.raises(ConfigError, match="max_speed"):
        get_controller("glosa:max_speed=1")
    with pytest.raises(ConfigError, match="must be a number"):
        get_controller("glosa:min_speed=fast")


def test_glosa_speed_factor_bounds_the_speed_in_sumo():
    # SUMO's GLOSA may speed an equipped vehicle up to max_speedfactor × the limit to make a green
    # (default 1.1); with 1.0 no vehicle exceeds the 13.9-m/s limit of the test approaches. The
    # device advises at the control-active light only, where a speed-up is rarer than it was with
    # the ghosts' lights too: 1,200 steps have one (400 did only with the ghosts, `glosa:ghosts=1`).
    from ecorust.sumo import run

    scenario = _scenario(steps=1200)
    capped = run(scenario, "glosa:max_speedfactor=1.0", seed=0, safety=False, score_emissions=False)
    assert capped.trajectories.height > 0
    assert capped.trajectories["speed"].max() <= 13.9 + 0.05
    free = run(scenario, "glosa:max_speedfactor=1.3", seed=0, safety=False, score_emissions=False)
    assert free.trajectories["speed"].max() > 13.9 + 0.5


#: The lane rules below (`pack`, `entry_busy`, `distance_price`) act on the column of gliding vehicles,
#: which the +10 g stop penalty of the sessions that built them made (the default until session 22);
#: with the −10 g default most of these vehicles stop instead, and the rules have little to act on.
GLIDING = "plan:stop_penalty=10,safe_follow=0"


def test_plan_packing_stores_more_vehicles_on_an_oversaturated_approach():
    # A and C get 1,200 veh/h on one lane at a 0.3 green share (capacity about 500 veh/h): the queue
    # reaches back to the lane start every red. (At 900 veh/h and 0.4, the setting before controlled
    # vehicles could accelerate faster than the human IDM, the queue now discharges fast enough that
    # packing no longer stores more.) With `pack` the controlled vehicles of a lane whose
    # rear stands at its entry close up behind their leaders, so the approach holds more vehicles
    # than under `plan` and fewer wait upstream (independent of the planner: counted in SUMO).
    from ecorust.sumo import run

    scenario = _three_legs("pack-test", 150.0, 13.9, 1200.0, 200.0, 0.3, 0.4, steps=800)
    packed = f"{GLIDING},pack=30,pack_mps=2"
    _option_is_safe_deterministic_and_acts(packed, GLIDING, scenario, 100)
    stored, wait = {}, {}
    for spec in (GLIDING, packed):
        result = run(scenario, spec, seed=0, safety=False, score_emissions=False)
        approach = result.trajectories.filter(pl.col("segment") == "approach")
        stored[spec] = approach.group_by("t").len()["len"].mean()
        wait[spec] = result.metrics["upstream_wait_s"]
    assert stored[packed] > stored[GLIDING], stored
    assert wait[packed] < wait[GLIDING], wait


def test_plan_with_a_busy_entry_keeps_the_upstream_platoon_moving():
    # A and C get 700 veh/h on one 150-m lane at a 0.45 green share. The upstream ghost discharges
    # platoons into the approach; a glide that begins at the lane start holds them up, and the
    # vehicles that miss the ghost's green wait on its feeders. With `entry_busy` a controlled
    # vehicle with a follower close behind does not slow within 100 m of its lane start, so fewer
    # wait upstream than under `plan` (counted in SUMO's outputs, independent of the planner).
    from ecorust.sumo import run

    scenario = _three_legs("entry-busy", 150.0, 13.9, 700.0, 300.0, 0.45, 0.35, steps=600)
    busy = f"{GLIDING},entry_busy=100"
    _option_is_safe_deterministic_and_acts(busy, GLIDING, scenario, 100)
    wait = {spec: run(scenario, spec, seed=0, safety=False, score_emissions=False).metrics["upstream_wait_s"]
            for spec in (GLIDING, busy)}
    assert wait[busy] < wait[GLIDING], wait


def test_plan_entry_settings_out_of_range_are_refused():
    with pytest.raises(ConfigError, match="entry_busy"):
        get_controller("plan:entry_busy=-1")
    with pytest.raises(ConfigError, match="entry_gap"):
        get_controller("plan:entry_busy=50,entry_gap=0")


def _distance_seconds(plan):
    """Seconds a plan spends before the stop line, each weighted by its distance from it (m·s)."""
    d, v = plan["distance_m"], plan["speed_mps"]
    dt = 2.0 * (d[:-1] - d[1:]) / np.maximum(v[:-1] + v[1:], 1e-9)
    return float((0.5 * (d[:-1] + d[1:]) * dt)[d[1:] >= 0].sum())


def test_plan_distance_price_keeps_speed_and_slows_nearer_the_line(car):
    # 250 m at the limit, the green 45 s away, stopping not allowed: the glide must lose about 27 s.
    # Under neuralmoves the cheapest glide coasts down from the start (coasting costs about idle).
    # Priced at 5 g/s per km of distance from the line, it keeps its speed longer and spends its
    # slow seconds nearer the line; it still crosses in the window, and its own CO2 is not below
    # the unpriced optimum's (up to the DP's time bins).
    suite, model = car
    plain = plan_single(suite, model, 250.0, 13.9, 13.9, 45.0, settings=PlanSettings(allow_stop=0.0))
    priced = plan_single(suite, model, 250.0, 13.9, 13.9, 45.0,
                         settings=PlanSettings(allow_stop=0.0, distance_price=5.0))
    assert plain["kind"] == priced["kind"] == "glide"
    assert 45.0 - 1e-6 <= priced["arrival_s"] <= 45.0 + PlanSettings().slack
    assert _distance_seconds(priced) < 0.8 * _distance_seconds(plain), (priced["speed_mps"], plain["speed_mps"])
    assert priced["co2_g"] >= plain["co2_g"] - 0.5
    # 50 m into the approach it is still well above the unpriced glide's speed there.
    at_50 = [float(np.interp(-200.0, -p["distance_m"], p["speed_mps"])) for p in (priced, plain)]
    assert at_50[0] >= at_50[1] + 2.0, at_50


def test_plan_distance_price_keeps_the_lane_entry_open_in_sumo():
    # The junction of the busy-entry test (700 veh/h on one 150-m lane): under `plan` the glides that
    # coast down from the lane start hold up the platoons the upstream ghost discharges, and the
    # vehicles that miss its green wait on the feeders. Priced by distance, the glides keep their
    # speed near the entry, and fewer wait upstream (counted in SUMO's outputs, independent of the
    # planner).
    from ecorust.sumo import run

    scenario = _three_legs("distance-price", 150.0, 13.9, 700.0, 300.0, 0.45, 0.35, steps=600)
    priced = f"{GLIDING},distance_price=5"
    _option_is_safe_deterministic_and_acts(priced, GLIDING, scenario, 100)
    wait = {spec: run(scenario, spec, seed=0, safety=False, score_emissions=False).metrics["upstream_wait_s"]
            for spec in (GLIDING, priced)}
    assert wait[priced] < wait[GLIDING], wait


def test_plan_distance_price_out_of_range_is_refused():
    with pytest.raises(ConfigError, match="distance_price"):
        get_controller("plan:distance_price=-1")


def _exit_co2_per_vehicle(result, suite_name):
    """CO2 (g per vehicle) on the exit legs, scored with ``suite_name``'s rates from the recorded
    trajectories (the scoring path, not the planner's tables)."""
    from ecorust.emissions import load_suite

    suite = load_suite(suite_name)
    rows = result.trajectories.filter(pl.col("segment") == "exit")
    models = suite.model_index(rows["vehicle_class"], rows["fuel"], rows["model_year"])
    rates = suite.rate_g_per_s(rows["speed"].to_numpy(), rows["accel"].to_numpy(), rows["grade"].to_numpy(), models,
                               20.0, 50.0)
    return float(rates.sum()) * 0.5 / rows["vehicle_id"].n_unique()


def test_plan_exit_dp_departs_as_the_suite_prices_it_in_sumo():
    # Past the stop line the rule accelerates at up to 1 m/s²; `study` prices accelerations up to about
    # 0.75 m/s² near idle and 1 m/s² at about four times that (a 2015 gasoline car at 8 m/s: 0.79 against
    # 3.40 g/s). With `exit_dp` the departure DP on the `study` rates (its stretch long enough for
    # 0.5 m/s²) departs more gently, and the exit legs cost less CO2 under `study`.
    from ecorust.sumo import run

    scenario = _scenario(steps=400)
    dp = "plan:suite=study,departure_accel=0.5,exit_dp=1"
    _option_is_safe_deterministic_and_acts(dp, "plan:suite=study,departure_accel=0.5,exit_dp=0", scenario, 100)
    exit_rule, exit_dp = (run(scenario, spec, seed=0, safety=False, score_emissions=False)
                          for spec in ("plan:suite=study,departure_accel=1,exit_dp=0", dp))
    assert _exit_co2_per_vehicle(exit_dp, "study") < 0.9 * _exit_co2_per_vehicle(exit_rule, "study")


def test_plan_exit_accel_caps_the_acceleration_past_the_line():
    # Past the stop line the controlled vehicles accelerate no faster than `exit_accel` (SUMO's own
    # trajectories; with the lifted IDM limit the default departs faster than that). A row's
    # acceleration is that of the step that led to it, so each vehicle's first row past the line still
    # shows its last command on the approach: left out.
    from ecorust.sumo import run

    scenario = _scenario(steps=400)
    past = {}
    for spec in ("plan", "plan:exit_accel=0.5"):
        rows = (run(scenario, spec, seed=0, safety=False, score_emissions=False).trajectories
                .filter(pl.col("segment").is_in(["junction", "exit"]) & pl.col("controlled")).sort("vehicle_id", "t")
                .filter(pl.col("t").rank("ordinal").over("vehicle_id") > 1))
        past[spec] = float(rows["accel"].max())
    assert past["plan:exit_accel=0.5"] <= 0.5 + 1e-6 < past["plan"], past


def test_plan_queue_settings_set_the_predicted_discharge(car):
    # One lane: three vehicles standing at the stop line (0, 7.5 and 15 m) and the controlled ego 250 m
    # back at 10 m/s; the light turns green in 20 s for 60 s. The queue model lets the head of the queue
    # cross `startup_s` after the onset and each next one `saturation_headway_s` later, so the ego can
    # cross no earlier than 20 + startup + 3 · headway (Rust `arrival`); it glides to cross then. The
    # queue_* settings must reach that model: a faster discharge moves the ego's crossing earlier.
    from ecorust._core import Planner
    from ecorust.control.plan import ACCEL_MIN, ACCEL_STEP, QUEUE, SPEED_STEP, rate_tables

    suite, model = car
    table = rate_tables(suite, np.array([model]), [(20.0, 50.0)], 14.0 * 1.2)
    arrivals = {}
    for headway, startup in ((QUEUE["saturation_headway_s"], QUEUE["startup_s"]), (1.8, 2.0)):
        # +10 g: the ego glides to its crossing (with −10 g it stops at the queue's tail instead).
        settings = parse_plan(f"stop_penalty=10,queue_headway={headway},queue_startup={startup}")
        planner = Planner(np.ascontiguousarray(table), SPEED_STEP, ACCEL_MIN, ACCEL_STEP, settings.kernel(),
                          settings.queue(), settings.replan)
        windows = np.full((1, 3, 2), np.inf)
        windows[0, 0] = (20.0, 80.0)
        planner.act(0.0, np.zeros(4, np.int64), np.array([0.0, 7.5, 15.0, 250.0]), np.array([0.0, 0.0, 0.0, 10.0]),
                    np.array([7], np.int64), np.array([3], np.int64), np.array([10.0]), np.array([14.0]),
                    np.zeros(1, np.int64), windows)
        kind, _, _, arrival, _, _ = planner.plan_of(7)
        earliest = 20.0 + startup + 3 * headway
        assert kind == 1 and earliest - 1e-6 <= arrival <= earliest + 1.5, (headway, startup, kind, arrival)
        arrivals[headway] = arrival
    assert arrivals[1.8] < arrivals[QUEUE["saturation_headway_s"]] - 3.0
    for bad in ("queue_headway=-1", "queue_accel=0", "queue_startup=inf"):
        with pytest.raises(ConfigError):
            parse_plan(bad)


def test_plan_safe_follow_brakes_gently_behind_its_leader_on_a_real_approach():
    # SLC 9 (peak, 100 %, seed 0, 700 steps), SUMO's SSM device: under `plan` a controlled vehicle can close
    # fast on a queue tail further back than its plan predicted and leave the stop to SUMO's safe speed,
    # a late hard brake (over 40 × 2 seeds × 1,500 steps, six times human's conflicts with TTC < 0.5 s;
    # issue-13 note, session 22). With `safe_follow=2` (the default) it follows its leader by the IDM's interaction
    # term with a comfortable 2 m/s², so no conflict needs a deceleration much beyond that: the largest
    # DRAC stays under the plan's own braking bound (accel_min, 2.5 m/s²) plus a margin, and no conflict
    # comes within 0.5 s. Safe (no red-light crossing), deterministic and acting on the test T.
    from ecorust.sumo import dataset_scenario, run

    _option_is_safe_deterministic_and_acts("plan", "plan:safe_follow=0", _scenario(steps=400), 50)
    scenario = dataset_scenario("salt-lake-city", "9", hour="peak", penetration=1.0, horizon_steps=700)
    found = {}
    for spec in ("plan:safe_follow=0", "plan"):
        conflicts = run(scenario, spec, seed=0, safety=True, score_emissions=False).conflicts
        ttc = conflicts["ttc_s"].fill_nan(None).drop_nulls()
        found[spec] = (conflicts["drac_mps2"].fill_nan(None).drop_nulls().max(), int((ttc < 0.5).sum()), int((ttc < 1.0).sum()))
    drac, close, near = found["plan"]
    assert drac <= 3.0 and close == 0, found
    assert near <= found["plan:safe_follow=0"][2], found
    with pytest.raises(ConfigError, match="safe_follow"):
        get_controller("plan:safe_follow=-1")
    for bad in ("safe_headway=-0.5", "safe_headway=inf", "safe_follow=inf"):
        with pytest.raises(ConfigError, match=bad.split("=")[0]):
            get_controller(f"plan:{bad}")


def test_plan_safe_idm_takes_the_desired_gap_of_the_vehicles_own_calibrated_driver():
    # `safe_idm=1`: the cap's desired gap s* = s0 + v T + v Δv / (2 √(a b)) with the demand row's own IDM T, a and b
    # (Treiber et al. 2000's interaction term), scaled by the plan's accel_max; without it, T = safe_headway and
    # √(a b) = √(accel_max · safe_follow). Checked against the formula by hand on one ego behind a standing leader.
    from types import SimpleNamespace

    state = SimpleNamespace(lane_key=np.array([3, 3]), distance_to_stop_m=np.array([20.0, 50.0]),
                            speed_mps=np.array([0.0, 10.0]), length_m=np.array([5.0, 5.0]), index=np.array([1, 0]))
    caps = {}
    for spec in ("plan", "plan:safe_idm=1"):
        controller = get_controller(spec)
        controller._min_gap = np.array([2.0, 2.5])
        controller._idm_tau = np.array([0.4, 0.9])
        controller._idm_comfort = np.sqrt(np.array([0.745, 0.7]) * np.array([1.6, 1.5]))
        out = controller._safe_follow(state, np.array([0, 1]), np.array([1]), np.array([10.0]), np.array([1.0]))
        caps[spec] = float(out[0])
    gap = 50.0 - 20.0 - 5.0
    own = 2.0 + 10.0 * 0.4 + 10.0 * 10.0 / (2.0 * np.sqrt(0.745 * 1.6))
    default = 2.0 + 10.0 * 1.0 + 10.0 * 10.0 / (2.0 * np.sqrt(2.0 * 2.0))
    assert caps["plan:safe_idm=1"] == pytest.approx(2.0 * (1.0 - (own / gap) ** 2))
    assert caps["plan"] == pytest.approx(2.0 * (1.0 - (default / gap) ** 2))
    # The calibrated driver anticipates a closing gap more (√(ab) ≈ 1.09 against 2 m/s²): it brakes harder here.
    assert caps["plan:safe_idm=1"] < caps["plan"] < 0


def test_plan_stop_penalty_defaults_to_the_planning_suites_own_value():
    # `stop_penalty` left unset takes the planning suite's value (STOP_PENALTY_G): −10 g under neuralmoves (and any
    # suite not listed), +10 g under `study` (issue-13 note, sessions 22–23); a value given is kept, 0 included,
    # and it is what the kernel gets.
    from ecorust.control.plan import STOP_PENALTY_G

    assert STOP_PENALTY_G == {"default": -10.0, "study": 10.0}
    cases = {"": -10.0, "suite=neuralmoves": -10.0, "suite=study": 10.0, "suite=study,stop_penalty=-10": -10.0,
             "suite=study,stop_penalty=0": 0.0, "stop_penalty=25": 25.0}
    for spec, grams in cases.items():
        settings = parse_plan(spec or None)
        assert settings.stop_penalty_g == grams and settings.kernel()["stop_penalty_g"] == grams, spec
    assert get_controller("plan:suite=study").settings.stop_penalty_g == 10.0
