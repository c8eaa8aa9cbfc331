"""SUMO SSM output parsing: undefined measures become NaN, never a number that breaks a mean."""

from __future__ import annotations

import math

from ecorust.sumo.metrics import SEVERE_TTC_S, read_ssm, severe_conflicts

# The layout of SUMO's SSM device output (one <conflict> per encounter); the second conflict has
# PET undefined as SUMO's INVALID_DOUBLE written as a number, the third as "NA".
SSM_XML = """<?xml version="1.0" encoding="UTF-8"?>
<SSMLog>
    <conflict begin="60.00" end="62.50" ego="a.1" foe="b.2">
        <minTTC time="61.00" position="10.0,5.0" type="2" value="1.85"/>
        <maxDRAC time="61.50" position="10.0,5.0" type="2" value="2.40"/>
        <PET time="62.00" position="10.0,5.0" type="4" value="1.20"/>
    </conflict>
    <conflict begin="70.00" end="71.00" ego="a.3" foe="b.4">
        <minTTC time="70.50" position="12.0,5.0" type="2" value="2.10"/>
        <maxDRAC time="70.50" position="12.0,5.0" type="2" value="1.10"/>
        <PET time="NA" position="NA" type="NA" value="-1.79769313486232e+308"/>
    </conflict>
    <conflict begin="80.00" end="81.00" ego="a.5" foe="b.6">
        <minTTC time="NA" position="NA" type="NA" value="NA"/>
        <maxDRAC time="80.50" position="12.0,5.0" type="2" value="0.50"/>
        <PET time="NA" position="NA" type="NA" value="NA"/>
    </conflict>
</SSMLog>
"""


def test_undefined_measures_are_nan(tmp_path):
    path = tmp_path / "ssm.xml"
    path.write_text(SSM_XML)
    conflicts = read_ssm(path)
    assert conflicts.height == 3
    assert conflicts["pet_s"][0] == 1.2
    assert math.isnan(conflicts["pet_s"][1])
    assert math.isnan(conflicts["pet_s"][2])
    assert math.isnan(conflicts["ttc_s"][2])
    assert conflicts["ttc_s"].to_list()[:2] == [1.85, 2.10]
    # The mean of the defined PET values is the one defined value (before: −inf after overflow).
    pet = conflicts["pet_s"].drop_nans().drop_nulls()
    assert pet.to_list() == [1.2]


def test_missing_file_gives_an_empty_table(tmp_path):
    assert read_ssm(tmp_path / "absent.xml").height == 0
    assert read_ssm(None).height == 0


def test_severe_conflicts_count_defined_ttc_below_the_threshold(tmp_path):
    path = tmp_path / "ssm.xml"
    path.write_text(SSM_XML)
    conflicts = read_ssm(path)
    # Minimum TTCs 1.85 s, 2.10 s and undefined: none is below the 1.5-s default, one below 2 s,
    # both defined ones below 3 s, and the undefined one never counts.
    assert SEVERE_TTC_S == 1.5
    assert severe_conflicts(conflicts) == 0
    assert severe_conflicts(conflicts, 2.0) == 1
    assert severe_conflicts(conflicts, 3.0) == 2
    assert severe_conflicts(read_ssm(None)) == 0


def test_the_mean_ttc_takes_only_ttcs_within_the_device_threshold(tmp_path):
    # SUMO's SSM device also records conflicts for their DRAC or PET, and those may carry any TTC: one at
    # 40 s and one at 2·10¹⁵ s (a near-zero closing speed, seen at SLC 9) would dominate a plain mean.
    # The mean takes the defined TTCs up to the device's 3-s TTC threshold only.
    import polars as pl
    import pytest

    from ecorust.sumo.metrics import SSM_TTC_THRESHOLD_S, mean_conflict_ttc

    path = tmp_path / "ssm.xml"
    path.write_text(SSM_XML)
    assert SSM_TTC_THRESHOLD_S == 3.0
    assert mean_conflict_ttc(read_ssm(path)) == pytest.approx((1.85 + 2.10) / 2)
    extra = pl.DataFrame({"ttc_s": [1.85, 2.10, float("nan"), 40.0, 2.0e15]})
    assert mean_conflict_ttc(extra) == pytest.approx((1.85 + 2.10) / 2)
    assert math.isnan(mean_conflict_ttc(pl.DataFrame({"ttc_s": [40.0]})))
    assert math.isnan(mean_conflict_ttc(read_ssm(None)))
