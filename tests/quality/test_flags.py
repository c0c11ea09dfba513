"""Functional flags: pass, fail, and unknown for each reason, on hand-made runs and a real bench file.

Runs are the nominal rack drive of RP7-M20 (Kinematics.rack_drive): −75 → +75 mm
and back at 5 mm/s, 100 Hz, 3000 samples a stroke. Rules: stroke ±75 mm, 90 %
of it (±67.5 mm) to be covered, gaps up to one pitch (6.99 mm), 2 mm at each
end of a stroke left out.
"""

from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.quality.flags import (
    Flag,
    RunRules,
    functional_flags,
    iso_grade_flag,
    pinion_torque_flag,
    rack_force_flag,
    rack_roll_flag,
    yoke_clearance_flag,
)

DATA = Path(__file__).parents[1] / "data"
PRODUCT = read_product(DATA / "products" / "RP7-M20.toml")
RULES = RunRules.from_product(PRODUCT)
KIN = Kinematics.rack_drive(PRODUCT)
S, DIRECTION = KIN.rack_position_mm, KIN.direction
UP = DIRECTION == 1


def _bump(height):
    """Yoke travel: `height` µm for |s| < 10 mm, 0 elsewhere; +20 µm on the return (guide hysteresis)."""
    return np.where(np.abs(S) < 10, height, 0.0) + np.where(UP, 0.0, 20.0)


def _yoke(values, rules=RULES):
    return yoke_clearance_flag(values, S, DIRECTION, 100.0, rules=rules)


def _force(up_N=165.0, down_N=170.0):
    return np.where(UP, up_N, -down_N)


def test_rules_come_from_the_product():
    assert (RULES.stroke_mm, RULES.min_stroke_fraction, RULES.reversal_exclusion_mm) == (75.0, 0.9, 2.0)
    assert RULES.max_gap_mm == pytest.approx(PRODUCT.transverse_pitch_mm)   # π·2/cos 26° = 6.9907 mm


def test_yoke_clearance_pass_is_per_stroke_peak_to_peak():
    # 50 µm bump in each stroke; the +20 µm between strokes is hysteresis, not clearance: 50, not 70.
    flag = _yoke(_bump(50.0))
    assert (flag.status, flag.value, flag.limit, flag.unit, flag.source) == ("pass", 50.0, (None, 100.0), "um", "measured")
    assert flag.passed and flag.reason == ""


def test_yoke_clearance_fail():
    flag = _yoke(_bump(120.0))
    assert (flag.status, flag.value) == ("fail", 120.0)
    assert "120" in flag.reason and not flag.passed


def test_missing_channel_is_unknown():
    flag = _yoke(None)
    assert (flag.status, flag.value) == ("unknown", None)
    assert "'yoke_position' missing" in flag.reason


def test_all_nan_channel_is_unknown():
    flag = _yoke(np.full(S.shape, np.nan))
    assert flag.status == "unknown" and "no finite value" in flag.reason


def test_short_stroke_is_unknown():
    # Data only up to +40 mm: the check needs −67.5..+67.5 mm.
    flag = _yoke(np.where(S <= 40, _bump(50.0), np.nan))
    assert flag.status == "unknown" and flag.value is None
    assert "needs -67.5..67.5 mm" in flag.reason


def test_short_stroke_that_already_fails_is_a_fail():
    # 120 µm seen within the part that was measured: the limit is broken whatever the rest holds.
    flag = _yoke(np.where(S <= 40, _bump(120.0), np.nan))
    assert (flag.status, flag.value) == ("fail", 120.0)


def test_gap_wider_than_a_tooth_space_is_unknown():
    # NaN for |s| < 5 mm: the samples either side are 10.05 mm apart (> 6.99 mm), a hole that could hide a space.
    flag = _yoke(np.where(np.abs(S) < 5, np.nan, 0.0))
    assert flag.status == "unknown" and "no data for 10.1 mm after -5.0 mm" in flag.reason
    # a 4 mm hole is fine
    assert _yoke(np.where(np.abs(S) < 2, np.nan, 0.0)).status == "pass"


def test_reading_outside_sensor_range_is_unknown_not_fail():
    values = _bump(50.0)
    values[100] = 2500.0   # beyond the ±2000 µm transducer: a fault, not a yoke 2.5 mm away
    flag = _yoke(values)
    assert flag.status == "unknown" and "sensor range -2000..2000" in flag.reason and "sample 100" in flag.reason


def test_sensor_range_from_the_product_file(product_with):
    rules = RunRules.from_product(product_with("[quality.sensor_ranges]\nyoke_position = [-5000.0, 5000.0]\n"))
    values = _bump(50.0)
    values[1500] = 2500.0   # now a plausible reading: a real 2.5 mm yoke lift, a fail
    assert _yoke(values, rules).status == "fail"
    assert rules.sensor_ranges["rack_force"] == (-2500.0, 2500.0)   # the others keep their defaults


def test_prediction_nan_outside_the_measured_spaces_is_unknown():
    # A rack whose 25 spaces span only ±60 mm: the model gives NaN beyond, short of ±67.5 mm.
    short = RackGeometry.perfect(PRODUCT)
    short = short.with_changes(position_mm=short.position_mm * 60.0 / short.position_mm[-1])
    pred = AnalyticalModel(PRODUCT).predict(short, KIN)
    assert np.isnan(pred.yoke_position_um[np.abs(S) > 60]).all()
    flag = yoke_clearance_flag(pred.yoke_position_um, S, DIRECTION, 100.0, rules=RULES,
                               source="predicted:analytical-1")
    assert (flag.status, flag.source) == ("unknown", "predicted:analytical-1")
    assert "data cover -60.0..60.0 mm" in flag.reason


def test_rack_force_pass_on_both_strokes():
    flag = rack_force_flag(_force(), S, DIRECTION, (150.0, 350.0), rules=RULES)
    assert (flag.status, flag.value, flag.unit) == ("pass", (165.0, 170.0), "N")


def test_rack_force_fail_names_the_stroke():
    flag = rack_force_flag(_force(down_N=120.0), S, DIRECTION, (150.0, 350.0), rules=RULES)
    assert (flag.status, flag.value) == ("fail", (120.0, 165.0))
    assert "stroke -y" in flag.reason and "stroke +y" not in flag.reason


def test_rack_force_needs_both_strokes():
    one_way = Kinematics.pinion_drive(PRODUCT)   # a single stroke, −75 -> +75 mm
    force = np.full(one_way.rack_position_mm.shape, 165.0)
    flag = rack_force_flag(force, one_way.rack_position_mm, one_way.direction, (150.0, 350.0), rules=RULES)
    assert flag.status == "unknown" and "stroke -y missing" in flag.reason


def test_rack_force_at_the_reversal_is_left_out(product_with):
    # The drive stops within the last 1 mm before each turn: the force falls to 0 there.
    force = np.where(np.abs(S) > 74.0, 0.0, _force())
    assert rack_force_flag(force, S, DIRECTION, (150.0, 350.0), rules=RULES).status == "pass"
    no_exclusion = RunRules.from_product(product_with("[quality]\nreversal_exclusion_mm = 0.0\n"))
    flag = rack_force_flag(force, S, DIRECTION, (150.0, 350.0), rules=no_exclusion)
    assert flag.status == "fail" and flag.value == (0.0, 170.0)


def test_pinion_torque_on_a_pinion_drive():
    run = Kinematics.pinion_drive(PRODUCT)
    s, d = run.rack_position_mm, run.direction

    def flag(torque):
        return pinion_torque_flag(np.full(s.shape, torque), s, d, (0.8, 2.0), rules=RULES)

    assert (flag(1.3).status, flag(1.3).value, flag(1.3).unit) == ("pass", (1.3, 1.3), "N*m")
    assert flag(2.5).status == "fail"
    assert flag(25.0).status == "unknown" and "sensor range" in flag(25.0).reason   # beyond the 20 N·m flange


def test_rack_roll_peak_to_peak():
    roll = np.where(np.abs(S) < 10, 0.10, 0.0)
    assert rack_roll_flag(roll, S, DIRECTION, 0.12, rules=RULES).status == "pass"
    assert rack_roll_flag(roll * 1.3, S, DIRECTION, 0.12, rules=RULES).status == "fail"   # 0.13 > 0.12


@pytest.mark.parametrize("iso_class, status", [(8, "pass"), (1, "pass"), (9, "fail"), (12, "fail"),
                                               (None, "unknown"), (float("nan"), "unknown")])
def test_iso_grade_flag(iso_class, status):
    flag = iso_grade_flag(iso_class, 8)
    assert flag.status == status and flag.limit == (None, 8)
    if iso_class == 12:
        assert "class >11" in flag.reason


def test_source_must_say_measured_or_which_model():
    for bad in ("model", "predicted:", "Measured"):
        with pytest.raises(ValueError, match="predicted:<model version>"):
            _yoke_with_source(bad)
    assert _yoke_with_source("predicted:multibody-0.3").source == "predicted:multibody-0.3"


def _yoke_with_source(source):
    return yoke_clearance_flag(_bump(50.0), S, DIRECTION, 100.0, rules=RULES, source=source)


def test_unknown_never_counts_as_pass():
    unknowns = [_yoke(None), _yoke(np.where(S <= 40, _bump(50.0), np.nan)), iso_grade_flag(None, 8),
                rack_force_flag(_force(), S, None, (150.0, 350.0), rules=RULES)]
    assert all(f.status == "unknown" and not f.passed for f in unknowns)
    # A gear set passes only if every flag passes: one unknown is enough to withhold it.
    flags = [_yoke(_bump(50.0)), unknowns[0]]
    assert not all(f.passed for f in flags)


def test_functional_flags_on_a_real_rack_drive():
    run = read_bench_csv(DATA / "bench" / "GS26-00002_rack_drive.csv")
    flags = {f.check: f for f in functional_flags(PRODUCT, run.data, iso_class=8)}
    assert all(isinstance(f, Flag) for f in flags.values())
    assert {name: f.status for name, f in flags.items()} == {
        "yoke_clearance": "pass", "rack_force": "pass", "rack_roll": "pass", "iso1328_grade": "pass",
        "pinion_torque": "unknown",   # a rack drive records no torque: that is the pinion drive's job
    }
    assert flags["yoke_clearance"].value < 100.0
    lo, hi = flags["rack_force"].value
    assert 150.0 <= lo <= hi <= 350.0


def test_functional_flags_on_a_prediction():
    rack = RackGeometry.perfect(PRODUCT)
    pred = AnalyticalModel(PRODUCT).predict(rack, KIN)
    channels = {**pred.channels(), "rack_position": S, "direction": DIRECTION}
    flags = {f.check: f for f in functional_flags(PRODUCT, channels, source="predicted:analytical-1", iso_class=1)}
    assert all(f.status == "pass" and f.source == "predicted:analytical-1" for f in flags.values())
    # perfect rack: no yoke travel, and the friction force of docs/models.md, 165.62 N, on both strokes
    assert flags["yoke_clearance"].value == 0.0
    assert flags["rack_force"].value == pytest.approx((165.6208, 165.6208), abs=1e-4)
