"""The quality stage's functional checks over a whole population of predicted racks at once.

:func:`rackqc.pipeline.quality.flags.functional_flags` judges one run in Python;
a Monte Carlo of 100,000 racks needs the same verdicts as array operations. The
rules are the same and read from the same places (the product's ``[limits]``
and ``[quality]``, :class:`~rackqc.pipeline.quality.flags.RunRules`), on the
nominal cycles the quality stage predicts its CMM-only flags on
(:mod:`rackqc.pipeline.quality.judge`): per stroke, the samples within
``reversal_exclusion_mm`` of its ends left out; peak-to-peak (the worse stroke)
against a maximum for yoke clearance and rack roll; |value| within a band on
both strokes for rack force and on the run's stroke for pinion torque; a value
outside its sensor range or a NaN makes the check unknown, as there.
``tests/design/test_judge.py`` holds it to ``functional_flags`` rack by rack.

The checks read whatever channels they are given: the Monte Carlo
(:mod:`rackqc.design.montecarlo`) gives the model's prediction plus the bench residual.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.pipeline.quality.flags import CHECK_CHANNEL, RunRules
from rackqc.pipeline.quality.judge import NOMINAL_RATE_HZ, NOMINAL_TESTS
from rackqc.pipeline.quality.settings import quality_settings

#: The functional checks a bench run shows, in the order the quality pages list them.
FUNCTIONAL = ("yoke_clearance", "rack_force", "pinion_torque", "rack_roll")
#: The checks of a peak-to-peak against a maximum; the others hold a magnitude within a band.
PEAK_TO_PEAK = ("yoke_clearance", "rack_roll")


def nominal_cycles(product: Product) -> dict[str, Kinematics]:
    """The nominal bench cycles of the quality stage's predicted flags, per test."""
    stroke = quality_settings(product).stroke_mm
    return {"rack_drive": Kinematics.rack_drive(product, stroke, rate_hz=NOMINAL_RATE_HZ),
            "pinion_drive": Kinematics.pinion_drive(product, stroke, rate_hz=NOMINAL_RATE_HZ)}


def stroke_slices(kin: Kinematics, rules: RunRules) -> list[slice]:
    """Per stroke of the cycle, the samples a check reads (the stroke's ends excluded), as slices:
    a nominal cycle runs each stroke in one piece, so a check reads views, never copies."""
    s, d = np.asarray(kin.rack_position_mm, float), np.asarray(kin.direction)
    out = []
    for sign in (1, -1):
        on = d == sign
        if on.any():
            lo, hi = s[on].min(), s[on].max()
            margin = rules.reversal_exclusion_mm
            keep = np.flatnonzero(on & (s >= lo + margin) & (s <= hi - margin))
            if keep.size == 0 or keep[-1] - keep[0] + 1 != keep.size:
                raise ValueError(f"the cycle's stroke {sign:+d} is not one piece of samples")
            out.append(slice(int(keep[0]), int(keep[-1]) + 1))
    return out


@dataclass(frozen=True)
class Verdicts:
    """Per check, arrays (n_racks,): fail and unknown (a pass is neither)."""

    fail: dict[str, np.ndarray]
    unknown: dict[str, np.ndarray]

    @property
    def any_unknown(self) -> np.ndarray:
        return np.any([self.unknown[c] for c in FUNCTIONAL], axis=0)

    @property
    def any_fail(self) -> np.ndarray:
        """A gear set fails when one check fails (a fail wins over an unknown, as in gear_set_flags)."""
        return np.any([self.fail[c] for c in FUNCTIONAL], axis=0)

    @property
    def passed(self) -> np.ndarray:
        return ~self.any_fail & ~self.any_unknown


def _unknown(values: np.ndarray, sensor: tuple[float, float]) -> np.ndarray:
    """A NaN anywhere (the model could not take the rack) or a reading outside the sensor range.
    Stricter than functional_flags, which drops NaN samples and then asks for coverage: a Monte Carlo
    rack is either predicted whole or not at all."""
    hi, lo = values.max(axis=1), values.min(axis=1)     # NaN propagates
    return ~(np.isfinite(hi) & np.isfinite(lo)) | (lo < sensor[0]) | (hi > sensor[1])


def peak_to_peak(values: np.ndarray, strokes: list[slice]) -> np.ndarray:
    """The worse stroke's peak-to-peak per rack (values (n_racks, n_samples))."""
    return np.max([np.ptp(values[:, s], axis=1) for s in strokes], axis=0)


def _magnitude_range(values: np.ndarray, strokes: list[slice]) -> np.ndarray:
    """(min, max) of |value| over the strokes' samples, (n_racks, 2): a band check fails when one stroke
    leaves the band, that is when the min over all strokes is below it or the max above it."""
    lo = np.min([np.abs(values[:, s]).min(axis=1) for s in strokes], axis=0)
    hi = np.max([np.abs(values[:, s]).max(axis=1) for s in strokes], axis=0)
    return np.column_stack([lo, hi])


@dataclass(frozen=True)
class Checked:
    """What each check reads, per rack: a peak-to-peak (n,) for yoke clearance and rack roll, the
    (min, max) magnitude (n, 2) for rack force and pinion torque, in the channel's unit; and
    whether the check is unknown (n,)."""

    values: dict[str, np.ndarray]
    unknown: dict[str, np.ndarray]


def checked_values(product: Product, channels: Mapping[str, np.ndarray], cycles: Mapping[str, Kinematics]) -> Checked:
    """The checked quantities from predicted channels (n_racks, n_samples) per channel, each on the
    cycle of the test that records it (:data:`~rackqc.pipeline.quality.judge.NOMINAL_TESTS`)."""
    rules = RunRules.from_product(product)
    test_of = {c: test for test, chans in NOMINAL_TESTS.items() for c in chans}
    values, unknown = {}, {}
    for check in FUNCTIONAL:
        channel = CHECK_CHANNEL[check]
        v, strokes = channels[channel], stroke_slices(cycles[test_of[channel]], rules)
        unknown[check] = _unknown(v, rules.sensor_ranges[channel])
        values[check] = peak_to_peak(v, strokes) if check in PEAK_TO_PEAK else _magnitude_range(v, strokes)
    return Checked(values, unknown)


def verdicts(product: Product, checked: Checked) -> Verdicts:
    """Fail and unknown per check against the product's ``[limits]``; a NaN value is unknown."""
    limits = product.limits
    maximum = {"yoke_clearance": limits.yoke_clearance_max_um, "rack_roll": limits.roll_pp_max_deg}
    band = {"rack_force": limits.rack_force_N, "pinion_torque": limits.pinion_torque_Nm}
    fail, unknown = {}, {}
    for check in FUNCTIONAL:
        v = checked.values[check]
        if check in PEAK_TO_PEAK:
            failed, nan = v > maximum[check], np.isnan(v)
        else:
            lo, hi = band[check]
            failed, nan = (v[:, 0] < lo) | (v[:, 1] > hi), np.isnan(v).any(axis=1)
        unknown[check] = checked.unknown[check] | nan
        # functional_flags: a reading outside the sensor range is unknown before it is a fail.
        fail[check] = failed & ~unknown[check]
    return Verdicts(fail, unknown)


def judge_channels(product: Product, channels: Mapping[str, np.ndarray], cycles: Mapping[str, Kinematics]) -> Verdicts:
    """Verdicts of the four functional checks from predicted channels (see :func:`checked_values`)."""
    return verdicts(product, checked_values(product, channels, cycles))


#: The columns of a bench residual: (check, None) for a peak-to-peak, (check, 0 | 1) for a band's min | max.
RESIDUAL_COLUMNS: tuple[tuple[str, int | None], ...] = (
    ("yoke_clearance", None), ("rack_force", 0), ("rack_force", 1), ("pinion_torque", 0), ("pinion_torque", 1),
    ("rack_roll", None))


def with_residual(checked: Checked, residual: np.ndarray) -> Checked:
    """The checked quantities as the bench would show them: ``residual`` (n_racks, 6), one row per rack in
    :data:`RESIDUAL_COLUMNS` order (measured minus predicted on a gear set of the plant), added."""
    values = {c: v.copy() for c, v in checked.values.items()}
    for j, (check, part) in enumerate(RESIDUAL_COLUMNS):
        if part is None:
            values[check] += residual[:, j]
        else:
            values[check][:, part] += residual[:, j]
    return Checked(values, checked.unknown)
