"""Bad inputs to the compiled observation kernel raise typed ecorust errors naming the parameter.

``ecorust._core.ObservationKernel`` (private API of ``Simulation``) used to raise bare
``ValueError``/``KeyError``; its errors now come from ``ecorust-control``'s ``ControlError``
through the one conversion point (``crates/ecorust-py/src/errors.rs``): bad data is a
:class:`DataError`, a bad setting or call order a :class:`ConfigError` (DESIGN §3).
"""

from __future__ import annotations

import numpy as np
import pytest
from ecorust._core import ObservationKernel
from ecorust.exceptions import ConfigError, DataError

LANES = ["in_0", "in_1"]
#: Per lane: key (edge code · 16 + index), index, lane count, role (0 = approach).
LANE_INTS = np.array([[0, 0, 2, 0], [1, 1, 2, 0]], dtype=np.int64)
#: Per lane: distance from the lane start to the stop line (m), speed limit (m/s).
LANE_FLOATS = np.array([[100.0, 13.9], [100.0, 13.9]])


def link_table(link: int = 0) -> np.ndarray:
    """One approach edge, 16 lane slots, two destination legs; every entry is signal ``link``."""
    return np.full((1, 16, 2), link, dtype=np.int64)


def kernel(link: int = 0) -> ObservationKernel:
    return ObservationKernel(LANES, LANE_INTS, LANE_FLOATS, 1, link_table(link))


def run_arguments(**changes) -> dict:
    """A valid ``set_run`` call (two vehicles, a two-link program tabulated on 4 grid points)."""
    grid = np.zeros((4, 2))
    arguments = dict(
        vehicle_rows={"v0": 0, "v1": 1},
        eco=np.array([True, False]),
        turn=np.array([1, 1], dtype=np.int64),
        destination=np.array([0, 1], dtype=np.int64),
        length_m=np.array([5.0, 5.0]),
        origin_speed_mps=np.array([13.9, 13.9]),
        origin_length_m=np.array([100.0, 100.0]),
        codes=np.zeros((4, 2), dtype=np.int8),
        time_left_s=grid + 2.0,
        to_green_1_s=grid,
        to_green_2_s=grid + 2.0,
        green_share=np.array([1.0, 1.0]),
        cycle_s=2.0,
        resolution_s=0.5,
        grid_size=4,
        penetration=0.5,
    )
    arguments.update(changes)
    return arguments


def ready(link: int = 0, **changes) -> ObservationKernel:
    observation_kernel = kernel(link)
    observation_kernel.set_run(**run_arguments(**changes))
    return observation_kernel


def observe_one(observation_kernel: ObservationKernel):
    observation_kernel.select(["v0", "v1"], ["in_0", "in_1"])
    return observation_kernel.observe([10.0, 8.0], [40.0, 60.0], [0, 0], 0.0)


def test_valid_inputs_observe_and_command():
    observation_kernel = ready()
    ids, ints, floats, controlled, controlled_ids, values = observe_one(observation_kernel)
    assert ids == ["v0", "v1"] and controlled_ids == ["v0"] and controlled.tolist() == [0]
    assert values.shape == (1, 41) and values.dtype == np.float32
    assert values[0, 0] == pytest.approx(10.0 / 13.9, rel=1e-6)  # speed / limit
    assert floats[3].tolist() == [60.0, 40.0]  # distance to the stop line (m)
    commanded, targets, released, ambiguous = observation_kernel.commands(np.array([1.0]), -3.0, 2.0, 0.5)
    assert commanded == ["v0"] and targets == [10.5] and released == [] and ambiguous == []


def _lane_ints(k):
    return ObservationKernel(LANES, LANE_INTS[:1], LANE_FLOATS, 1, link_table())


def _lane_floats(k):
    return ObservationKernel(LANES, LANE_INTS, LANE_FLOATS[:, :1].copy(), 1, link_table())


CASES = [
    # (what, kernel to call: fresh or after a valid set_run, call, error class, message naming the parameter)
    ("lane table rows", kernel, _lane_ints, DataError, "`lane_ints` must have shape [2, 4], got [1, 4]"),
    ("lane float columns", kernel, _lane_floats, DataError, "`lane_floats` must have shape [2, 2], got [2, 1]"),
    ("per-vehicle length", kernel, lambda k: k.set_run(**run_arguments(turn=np.array([1], dtype=np.int64))),
     DataError, "`turn` has 1 rows, `eco` has 2"),
    ("timer table shape", kernel, lambda k: k.set_run(**run_arguments(time_left_s=np.zeros((3, 2)))),
     DataError, "`time_left_s` must have shape [4, 2], got [3, 2]"),
    ("grid size", kernel, lambda k: k.set_run(**run_arguments(grid_size=5)), DataError, "`codes` has 8 rows"),
    ("green share", kernel, lambda k: k.set_run(**run_arguments(green_share=np.ones(3))), DataError,
     "`green_share` has 3 rows"),
    ("penetration", kernel, lambda k: k.set_run(**run_arguments(penetration=1.5)), ConfigError,
     "`penetration` must be a share in 0–1, got `1.5`"),
    ("resolution", kernel, lambda k: k.set_run(**run_arguments(resolution_s=0.0)), ConfigError,
     "`resolution_s` must be"),
    ("select before set_run", kernel, lambda k: k.select(["v0"], ["in_0"]), ConfigError,
     "`ObservationKernel.select` needs `set_run` first"),
    ("ids and lanes", ready, lambda k: k.select(["v0"], []), DataError, "`lanes` has 0 rows, `ids` has 1"),
    ("unknown vehicle", ready, lambda k: k.select(["v9"], ["in_0"]), DataError,
     "vehicle `v9` is not in the demand table"),
    ("observe lengths", ready, lambda k: (k.select(["v0"], ["in_0"]), k.observe([], [1.0], [0], 0.0)), DataError,
     "`speed_mps` has 0 rows, the vehicles of the last `select` has 1"),
    ("accelerations", ready, lambda k: (observe_one(k), k.commands(np.zeros(2), -3.0, 2.0, 0.5)), DataError,
     "`accelerations` has 2 rows, the controlled vehicles of the last observation has 1"),
    ("signal link", lambda: ready(link=7), observe_one, DataError,
     "signal link `7` is outside the program's 2 links (`link_table`)"),
    ("no link", lambda: ready(destination=np.array([5, 1], dtype=np.int64)), observe_one, DataError,
     "`link_table` has no entry for edge code `0`, lane `0`, destination `5`"),
]


@pytest.mark.parametrize(("what", "make", "call", "error", "message"), CASES, ids=[case[0] for case in CASES])
def test_bad_input_raises_typed_error_naming_the_parameter(what, make, call, error, message):
    with pytest.raises(error) as caught:
        call(make())
    assert message in str(caught.value)
    assert not isinstance(caught.value, (ValueError, KeyError))
