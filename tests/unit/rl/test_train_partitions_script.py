"""``scripts/train_partitions.py``: the shipping rule and the selection file it keeps, against known answers."""

from __future__ import annotations

import json

import pytest


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("train_partitions")


def test_a_policy_ships_only_when_its_interval_against_plan_reaches_zero(script):
    assert script.ships({"minus_reference_high": 0.0})
    assert script.ships({"minus_reference_high": 0.31})
    assert not script.ships({"minus_reference_high": -0.01})
    assert not script.ships({"minus_reference_high": float("nan")})  # an evaluation without completed vehicles
    assert not script.ships({})


def test_ship_adds_and_removes_a_partition_per_variant_and_keeps_the_others(script, tmp_path):
    from ecorust.rl.controller import shipped_partitions

    (tmp_path / "selection.json").write_text(json.dumps({"pi1": ["adoption100-lanes1-phases1"], "pi2": []}))
    script.ship("adoption10-lanes1-phases1", tmp_path, {"pi1": True, "pi2": True})
    assert shipped_partitions(tmp_path) == {"pi1": ["adoption10-lanes1-phases1", "adoption100-lanes1-phases1"],
                                            "pi2": ["adoption10-lanes1-phases1"]}
    script.ship("adoption100-lanes1-phases1", tmp_path, {"pi1": False, "pi2": False})
    assert shipped_partitions(tmp_path) == {"pi1": ["adoption10-lanes1-phases1"], "pi2": ["adoption10-lanes1-phases1"]}
    # No selection file yet: it is created.
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    script.ship("adoption20-lanes2-phases1", fresh, {"pi1": False, "pi2": True})
    assert shipped_partitions(fresh) == {"pi1": [], "pi2": ["adoption20-lanes2-phases1"]}


def test_a_fine_tune_starts_from_the_checkpoint_else_the_shipped_policy_else_stops(script, tmp_path):
    runs, policies = tmp_path / "runs", tmp_path / "policies"
    shipped = policies / "adoption100-lanes4+" / "pi2"
    with pytest.raises(SystemExit, match="train its 100 % partition first"):
        script.warm_start_source("lanes4+", "pi2", runs, policies)
    shipped.mkdir(parents=True)
    (shipped / "policy.safetensors").write_bytes(b"")
    assert script.warm_start_source("lanes4+", "pi2", runs, policies) == shipped
    checkpoint = runs / "adoption100-lanes4+" / "pi2" / "checkpoint.pt"
    checkpoint.parent.mkdir(parents=True)
    checkpoint.write_bytes(b"")
    assert script.warm_start_source("lanes4+", "pi2", runs, policies) == checkpoint
    assert script._relative(checkpoint, runs) == "adoption100-lanes4+/pi2/checkpoint.pt"
    assert script.warm_start_label(None) == "from scratch"
    assert script.warm_start_label("adoption100-lanes4+/pi2/checkpoint.pt") == "warm-started from adoption100-lanes4+"
    assert script.warm_start_label("data/policies/adoption100-lanes4+/pi2") == (
        "warm-started from adoption100-lanes4+ (shipped actor, fresh critic)")
