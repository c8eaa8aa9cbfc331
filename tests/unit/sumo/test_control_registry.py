"""Controller registry and built-ins."""

from __future__ import annotations

import numpy as np
import pytest

from ecorust.control import (
    ACCEL_BOUNDS_MPS2,
    OBSERVATION_SIZE,
    Controller,
    available_controllers,
    get_controller,
    parse_settings_spec,
    register_controller,
)
from ecorust.exceptions import ConfigError


@pytest.mark.parametrize(
    ("spec", "needs", "device"),
    [("human", False, None), ("glosa", False, "glosa"), ("random", True, None), ("random:3", True, None), ("constant:1", True, None)],
)
def test_builtins(spec, needs, device):
    controller = get_controller(spec)
    assert controller.needs_observations is needs
    assert controller.sumo_device == device


def test_random_controller_is_seeded_and_bounded():
    observations = np.zeros((50, OBSERVATION_SIZE), np.float32)
    first, second = get_controller("random:1"), get_controller("random:1")
    first.reset(4)
    second.reset(4)
    a, b = first.act(observations, [""] * 50), second.act(observations, [""] * 50)
    assert np.array_equal(a, b)
    assert a.min() >= ACCEL_BOUNDS_MPS2[0] and a.max() <= ACCEL_BOUNDS_MPS2[1]


@pytest.mark.parametrize("spec", ["nope", "constant", "constant:fast", "random:x"])
def test_unknown_or_malformed(spec):
    with pytest.raises(ConfigError):
        get_controller(spec)


def test_register_a_prefix():
    class Brake(Controller):
        name = "brake"

        def __init__(self, strength):
            self.strength = float(strength or 1.0)

        def act(self, observations, vehicle_ids):
            return np.full(len(observations), -self.strength)

    register_controller("test-brake", Brake, replace=True)
    assert "test-brake" in available_controllers()
    assert get_controller("test-brake:2").act(np.zeros((3, OBSERVATION_SIZE)), ["a", "b", "c"]).tolist() == [-2.0] * 3
    with pytest.raises(ConfigError):
        register_controller("test-brake", Brake)
    with pytest.raises(ConfigError):
        register_controller("bad:name", Brake)


def test_settings_spec_parser_reads_numbers_and_text_and_skips_empty_parts():
    assert parse_settings_spec("plan", "suite= study ,replan=1,", {"suite", "replan"}, text={"suite"}) == {
        "suite": "study", "replan": 1.0}
    assert parse_settings_spec("plan", None, {"replan"}) == {}


@pytest.mark.parametrize(("spec", "message"), [
    ("plan:nope=1", "controller `plan:nope=1`: unknown setting `nope`; known: "),
    ("plan:replan=fast", "controller `plan:replan=fast`: `replan` must be a number, got `fast`"),
    ("plan:replan=inf", "controller `plan:replan=inf`: `replan` must be finite, got `inf`"),
    ("anticipate:nope=1", "controller `anticipate:nope=1`: unknown setting `nope`; known: "),
    ("anticipate:lead=nan", "controller `anticipate:lead=nan`: `lead` must be finite, got `nan`"),
    ("glosa:nope=1", "controller `glosa:nope=1`: unknown setting `nope`; known: ghosts, max_speedfactor, min_speed"),
    ("glosa:min_speed=-1", "controller `glosa:min_speed=-1`: `min_speed` must be finite and ≥ 0, got -1.0"),
])
def test_every_settings_spec_is_refused_the_same_way(spec, message):
    """plan, anticipate and glosa share one parser: the same message names the spec and the setting."""
    with pytest.raises(ConfigError) as raised:
        get_controller(spec)
    assert str(raised.value).startswith(message)


def test_controllers_need_no_sumo_options_unless_they_say_so():
    assert Controller().sumo_options() == []
    assert get_controller("constant:1").sumo_options() == []
