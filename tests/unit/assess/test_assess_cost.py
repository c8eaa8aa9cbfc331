"""The cost model's load term (`ecorust.assess.cost`) against answers of the fluid model worked by hand,
and the printed estimate priced by it."""

from __future__ import annotations

import pytest

from ecorust.assess.cost import FEEDER_S, JAM_SPACING_M, expected_vehicle_steps
from ecorust.assess.profiles import PROFILES, Run, run_cost_s
from ecorust.sumo.network import Leg
from ecorust.sumo.scenario import Scenario
from ecorust.sumo.signal import SignalPlan

RATE_VPH = 360.0  # 0.1 veh/s
LENGTH_M = 200.0
SPEED = 10.0


def _scenario(served: str, warmup_steps: int, horizon_steps: int, green_s: float = 1e5, inflow: float = RATE_VPH,
              lanes: int = 1, length: float = LENGTH_M) -> Scenario:
    legs = (
        Leg(name="A", num_lane_in=lanes, num_lane_out=0, lane_length_m=length, speed_limit_mps=SPEED,
            inflow_vph_per_lane=inflow),
        Leg(name="C", num_lane_in=0, num_lane_out=1, lane_length_m=LENGTH_M, speed_limit_mps=SPEED),
    )
    plan = SignalPlan(groups=((served,),), greens_s=(green_s,), yellow_s=0.0, all_red_s=90.0 - green_s if green_s < 90 else 0.0)
    return Scenario(key="cost-test", legs=legs, signal=plan, warmup_steps=warmup_steps, horizon_steps=horizon_steps)


def test_always_green_holds_demand_times_travel_time():
    # After the fill-up (warm-up 100 s > 55 s of travel) the network holds q × (feeder + approach + exit).
    steady = 0.1 * (FEEDER_S + LENGTH_M / SPEED + LENGTH_M / SPEED)
    assert steady == pytest.approx(5.5)
    assert expected_vehicle_steps(_scenario("A", 200, 400)) == pytest.approx(steady * 400, rel=0.03)


def test_never_green_fills_the_storage_and_blocks_the_rest():
    # A leg no group serves: its queue fills the lane (length / jam spacing) and later arrivals wait
    # outside the network; nothing leaves. Filled after (3.5 + 26.7) / 0.1 ≈ 302 s < 400 s of warm-up.
    full = 0.1 * (FEEDER_S + LENGTH_M / SPEED) + LENGTH_M / JAM_SPACING_M
    assert expected_vehicle_steps(_scenario("C", 800, 200)) == pytest.approx(full * 200, rel=1e-6)


def test_oversaturation_grows_faster_than_the_horizon():
    # Under capacity, twice the horizon is twice the vehicle-steps; over capacity (demand 0.5 veh/s on
    # one lane, green 20 of 90 s: capacity 0.09 veh/s) the queue keeps growing, so it is more than twice.
    light = [expected_vehicle_steps(_scenario("A", 50, h)) for h in (600, 1200)]
    assert light[1] / light[0] == pytest.approx(2.0, rel=0.05)
    heavy = [expected_vehicle_steps(_scenario("A", 50, h, green_s=20.0, inflow=1800.0, length=750.0)) for h in (600, 1200)]
    assert heavy[1] / heavy[0] > 2.3


def test_the_cost_grows_with_the_load_and_the_ssm_device():
    quick = PROFILES["quick"]
    run = Run(hour="peak", controller="glosa", penetration=1.0, inflow_increase_pct=0.0, replicate=0, score=True, safety=False)
    light, heavy = run_cost_s(quick, run, 10_000.0), run_cost_s(quick, run, 40_000.0)
    assert 0 < light < heavy
    with_ssm = run_cost_s(quick, Run(**{**run.__dict__, "safety": True}), 40_000.0)
    assert with_ssm > heavy
    # Without a known load the model assumes its default density and still prices the raised inflow.
    stressed = Run(**{**run.__dict__, "inflow_increase_pct": 25.0, "score": False})
    assert run_cost_s(quick, stressed) > run_cost_s(quick, run)
