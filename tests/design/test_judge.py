"""The Monte Carlo's array verdicts are the quality stage's own, rack by rack."""

from __future__ import annotations

import numpy as np

from rackqc.design import judge, montecarlo
from rackqc.physics.analytical import predict_population
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.quality.judge import NOMINAL_TESTS, predicted_flags


def _rows(racks: RackGeometry, n: int) -> list[RackGeometry]:
    return [racks.row(i) for i in range(n)]


def test_verdicts_equal_functional_flags_per_rack(product, racks):
    """predicted_flags runs functional_flags and gear_set_flags rack by rack on the same nominal
    cycles; the vectorised verdicts must agree on every rack and check, passes and fails both."""
    n = 120
    stored = predicted_flags(product, _rows(racks, n), [5.0] * n, "predicted:analytical")
    got = montecarlo._judge(product, _subset(racks, n),
                            judge.nominal_cycles(product), None)
    statuses = {c: np.array([next(f.status for f in flags if f.check == c) for flags in stored])
                for c in judge.FUNCTIONAL}
    for c in judge.FUNCTIONAL:
        expected_fail = statuses[c] == "fail"
        assert (got.fail[c] == expected_fail).all(), c
        assert (got.unknown[c] == (statuses[c] == "unknown")).all(), c
    # The limits are tight enough that the comparison covers both outcomes.
    assert 0 < got.fail["yoke_clearance"].sum() < n and 0 < got.fail["rack_roll"].sum() < n


def test_checked_values_equal_the_flags_values(product, racks):
    n = 40
    stored = predicted_flags(product, _rows(racks, n), [5.0] * n, "predicted:analytical")
    checked = montecarlo.predict_checked(product, _subset(racks, n), judge.nominal_cycles(product))
    for i, flags in enumerate(stored):
        by = {f.check: f for f in flags}
        assert checked.values["yoke_clearance"][i] == by["yoke_clearance"].value
        assert checked.values["rack_roll"][i] == by["rack_roll"].value
        assert tuple(checked.values["rack_force"][i]) == by["rack_force"].value


def test_sensor_range_makes_unknown_and_nan_too(product, racks):
    n = 5
    cycles = judge.nominal_cycles(product)
    checked = montecarlo.predict_checked(product, _subset(racks, n), cycles)
    channels = {}
    for test, kin in cycles.items():
        predicted = predict_population(product, _subset(racks, n), kin).channels()
        channels |= {c: predicted[c] for c in NOMINAL_TESTS[test]}
    channels["yoke_position"] = channels["yoke_position"].copy()
    channels["yoke_position"][0, 10] = 5000.0          # beyond the ±2000 µm LVDT
    channels["rack_force"] = channels["rack_force"].copy()
    channels["rack_force"][1, 3] = np.nan
    v = judge.judge_channels(product, channels, cycles)
    assert v.unknown["yoke_clearance"][0] and not v.fail["yoke_clearance"][0]
    assert v.unknown["rack_force"][1] and not v.passed[1]
    assert not v.unknown["yoke_clearance"][2:].any()
    assert checked.values["yoke_clearance"].shape == (n,)


def _subset(racks: RackGeometry, n: int) -> RackGeometry:
    return RackGeometry(*(getattr(racks, f)[:n] for f in RackGeometry.__dataclass_fields__))
