"""Functional flags of a gear set (seed §3): pass, fail or unknown, never a silent pass.

The same functions judge a measured bench run and a model's prediction: they
take plain arrays (channel values, rack position, stroke direction) and say
where the verdict comes from (``source`` = "measured" or "predicted:<model version>").

A check is **unknown** when its data cannot support a pass: the channel is
missing or has no finite value, a reading (or the rack position) lies outside
the channel's plausible sensor range, or a stroke the check needs is missing or
not covered (finite samples from −f·stroke to +f·stroke with no gap wider than
``max_gap_mm``; a prediction is NaN beyond the measured spaces, so it fails to
cover there too). A **fail** needs no full coverage: a limit already broken
by part of the run stays broken, so it is reported as fail.

Samples within ``reversal_exclusion_mm`` of either end of a stroke belong to
neither stroke: there the drive stops and reverses, the force passes through
zero and the yoke and roll hysteresis flips sides (docs/quality.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Mapping, Sequence

import numpy as np

from rackqc.domain.channels import CHANNEL_UNITS
from rackqc.domain.product import Product
from rackqc.pipeline.quality.iso1328 import WORSE_THAN_11
from rackqc.pipeline.quality.settings import quality_settings

Status = Literal["pass", "fail", "unknown"]
_STROKES = {1: "stroke +y", -1: "stroke -y"}
#: The bench channel each functional check reads; the ISO class reads none (it is the rack's).
CHECK_CHANNEL = {"yoke_clearance": "yoke_position", "rack_force": "rack_force",
                 "pinion_torque": "pinion_torque", "rack_roll": "rack_roll"}
_RANK = {"fail": 0, "unknown": 1, "pass": 2}


@dataclass(frozen=True)
class Flag:
    """One functional check of one gear set.

    value: the checked quantity (a peak-to-peak, or the (min, max) of a
        magnitude for a band check, or the ISO class); None when unknown.
    limit: (lo, hi); lo is None for a maximum.
    reason: why it is not a pass (empty for a pass).
    """

    check: str
    status: Status
    value: float | tuple[float, float] | None
    limit: tuple[float | None, float]
    unit: str
    source: str
    reason: str = ""

    @property
    def passed(self) -> bool:
        """True only for a pass: unknown is not a pass."""
        return self.status == "pass"


@dataclass(frozen=True)
class RunRules:
    """What a run must cover for a check to pass (``[quality]`` of the product file)."""

    stroke_mm: float
    min_stroke_fraction: float
    max_gap_mm: float
    reversal_exclusion_mm: float
    sensor_ranges: Mapping[str, tuple[float, float]]

    @classmethod
    def from_product(cls, product: Product) -> "RunRules":
        s = quality_settings(product)
        # A gap wider than one tooth space could hide that whole space's error.
        gap = s.max_gap_mm if s.max_gap_mm is not None else product.transverse_pitch_mm
        return cls(s.stroke_mm, s.min_stroke_fraction, gap, s.reversal_exclusion_mm, s.sensor_ranges)


def yoke_clearance_flag(yoke_position_um, rack_position_mm, direction, max_um, *, rules, source="measured"):
    """Yoke clearance (seed §3.1): peak-to-peak yoke travel ≤ max_um, µm.

    Peak-to-peak within each stroke, the worse stroke counts: the offset
    between strokes is guide hysteresis or drift (physics.md), not centre distance.
    """
    return _peak_to_peak_flag("yoke_clearance", "yoke_position", yoke_position_um, rack_position_mm,
                              direction, max_um, rules, source)


def rack_roll_flag(rack_roll_deg, rack_position_mm, direction, max_deg, *, rules, source="measured"):
    """Rack rolling (seed §3.4): peak-to-peak roll ≤ max_deg, deg, the worse stroke."""
    return _peak_to_peak_flag("rack_roll", "rack_roll", rack_roll_deg, rack_position_mm,
                              direction, max_deg, rules, source)


def rack_force_flag(rack_force_N, rack_position_mm, direction, band_N, *, rules, source="measured"):
    """Rack displacement force (seed §3.2): |F| within band_N on both strokes, N."""
    return _band_flag("rack_force", "rack_force", rack_force_N, rack_position_mm, direction,
                      band_N, rules, source, both_strokes=True)


def pinion_torque_flag(pinion_torque_Nm, rack_position_mm, direction, band_Nm, *, rules, source="measured"):
    """Steering pinion torque (seed §3.3): |T| within band_Nm on every stroke of the run, N·m."""
    return _band_flag("pinion_torque", "pinion_torque", pinion_torque_Nm, rack_position_mm, direction,
                      band_Nm, rules, source, both_strokes=False)


def iso_grade_flag(iso_class, max_class, *, source="measured"):
    """ISO 1328-1 class of the rack ≤ max_class; unknown when the class is (None or NaN)."""
    _check_source(source)
    limit = (None, max_class)
    if iso_class is None or math.isnan(iso_class):
        return Flag("iso1328_grade", "unknown", None, limit, "class", source,
                    "no ISO 1328-1 class: a CMM value it needs is missing")
    shown = ">11" if iso_class >= WORSE_THAN_11 else f"{iso_class:g}"
    if iso_class > max_class:
        return Flag("iso1328_grade", "fail", float(iso_class), limit, "class", source,
                    f"class {shown} is worse than class {max_class}")
    return Flag("iso1328_grade", "pass", float(iso_class), limit, "class", source)


def functional_flags(product: Product, channels: Mapping, *, source="measured", iso_class=None) -> list[Flag]:
    """Every seed §3 check plus the ISO class, against the product's ``[limits]``.

    channels: canonical channel name -> array (a BenchRun's ``data``, or a
    Prediction's ``channels()`` with the Kinematics' ``rack_position`` and
    ``direction``). A channel the run does not record gives an unknown flag.
    """
    rules, limits = RunRules.from_product(product), product.limits
    pos, direction = channels.get("rack_position"), channels.get("direction")
    common = {"rules": rules, "source": source}
    return [
        yoke_clearance_flag(channels.get("yoke_position"), pos, direction, limits.yoke_clearance_max_um, **common),
        rack_force_flag(channels.get("rack_force"), pos, direction, limits.rack_force_N, **common),
        pinion_torque_flag(channels.get("pinion_torque"), pos, direction, limits.pinion_torque_Nm, **common),
        rack_roll_flag(channels.get("rack_roll"), pos, direction, limits.roll_pp_max_deg, **common),
        iso_grade_flag(iso_class, limits.iso1328_grade_max, source=source),
    ]


def gear_set_flags(per_run: Sequence[tuple[Mapping, list[Flag]]]) -> list[tuple[int, Flag]]:
    """One flag per check over a gear set's runs, each with the index of the run it came from.

    per_run: (channels, functional_flags(...)) of each run. A check is judged on the runs that
    record its channel (a rack drive has no torque); among them a fail wins, then an unknown:
    a gear set passes a check only if every run that could show it passes. The ISO class is
    the rack's, the same in every run, so the first run's flag stands.
    """
    if not per_run:
        return []
    out = []
    for i, first in enumerate(per_run[0][1]):
        channel = CHECK_CHANNEL.get(first.check)
        candidates = [(k, flags[i]) for k, (channels, flags) in enumerate(per_run)
                      if channel is not None and channel in channels] or [(0, first)]
        out.append(min(candidates, key=lambda pair: _RANK[pair[1].status]))
    return out


def _peak_to_peak_flag(check, channel, values, position, direction, max_value, rules, source):
    unit, limit = CHANNEL_UNITS[channel], (None, max_value)
    strokes, reason = _strokes(channel, values, position, direction, rules, source)
    if reason:
        return Flag(check, "unknown", None, limit, unit, source, reason)
    pp = {sign: float(np.ptp(v)) for sign, (v, _) in strokes.items() if v.size}
    if not pp:
        return Flag(check, "unknown", None, limit, unit, source, "no usable sample")
    worst = max(pp, key=pp.get)
    if pp[worst] > max_value:
        return Flag(check, "fail", pp[worst], limit, unit, source,
                    f"{_STROKES[worst]}: peak-to-peak {pp[worst]:g} {unit} > {max_value:g} {unit}")
    gaps = _coverage_problems(strokes, strokes.keys(), rules)
    if gaps:
        return Flag(check, "unknown", None, limit, unit, source,
                    f"{gaps}; peak-to-peak so far {pp[worst]:g} {unit}")
    return Flag(check, "pass", pp[worst], limit, unit, source)


def _band_flag(check, channel, values, position, direction, band, rules, source, both_strokes):
    unit, (lo, hi) = CHANNEL_UNITS[channel], band
    strokes, reason = _strokes(channel, values, position, direction, rules, source)
    if reason:
        return Flag(check, "unknown", None, (lo, hi), unit, source, reason)
    used = {sign: np.abs(v) for sign, (v, _) in strokes.items() if v.size}
    if not used:
        return Flag(check, "unknown", None, (lo, hi), unit, source, "no usable sample")
    seen = (float(min(m.min() for m in used.values())), float(max(m.max() for m in used.values())))
    outside = [f"{_STROKES[s]}: |value| {m.min():g}..{m.max():g} {unit}" for s, m in used.items()
               if m.min() < lo or m.max() > hi]
    if outside:
        return Flag(check, "fail", seen, (lo, hi), unit, source,
                    "; ".join(outside) + f" outside {lo:g}..{hi:g} {unit}")
    needed = (1, -1) if both_strokes else tuple(strokes)
    gaps = _coverage_problems(strokes, needed, rules)
    if gaps:
        return Flag(check, "unknown", None, (lo, hi), unit, source, gaps)
    return Flag(check, "pass", seen, (lo, hi), unit, source)


def _strokes(channel, values, position, direction, rules, source):
    """Usable (values, positions) per stroke direction, or the reason there are none."""
    _check_source(source)
    if values is None:
        return None, f"channel '{channel}' missing"
    if position is None or direction is None:
        return None, "rack position or stroke direction missing"
    v, s = np.asarray(values, dtype=float), np.asarray(position, dtype=float)
    d = np.asarray(direction)
    if not (v.shape == s.shape == d.shape):
        raise ValueError(f"'{channel}' {v.shape}, rack position {s.shape} and direction {d.shape} differ")
    for name, arr in ((channel, v), ("rack_position", s)):
        if not np.isfinite(arr).any():
            return None, f"channel '{name}' has no finite value"
        lo, hi = rules.sensor_ranges[name]
        bad = np.isfinite(arr) & ((arr < lo) | (arr > hi))
        if bad.any():
            i = int(np.argmax(bad))
            return None, (f"{int(bad.sum())} sample(s) of '{name}' outside its sensor range {lo:g}..{hi:g} "
                          f"{CHANNEL_UNITS[name]} (first: sample {i}, {arr[i]:g})")
    strokes = {}
    for sign in (1, -1):
        if not (d == sign).any():
            continue   # the run has no such stroke (a pinion drive has one)
        val, pos = v[d == sign], s[d == sign]
        finite = np.isfinite(val) & np.isfinite(pos)
        if not finite.any():
            strokes[sign] = (val[finite], pos[finite])
            continue
        # The ends of the stroke's own travel: where the drive starts, stops or reverses.
        start, end = np.nanmin(pos), np.nanmax(pos)
        keep = finite & (pos >= start + rules.reversal_exclusion_mm) & (pos <= end - rules.reversal_exclusion_mm)
        strokes[sign] = (val[keep], pos[keep])
    return strokes, None


def _coverage_problems(strokes, needed, rules) -> str:
    """Why the needed strokes do not cover the run's range ('' if they do)."""
    need = rules.min_stroke_fraction * rules.stroke_mm
    problems = []
    for sign in needed:
        if sign not in strokes:
            problems.append(f"{_STROKES[sign]} missing from the run")
            continue
        pos = np.sort(strokes[sign][1])
        if pos.size == 0 or pos[0] > -need or pos[-1] < need:
            covered = f"{pos[0]:.1f}..{pos[-1]:.1f} mm" if pos.size else "nothing"
            problems.append(f"{_STROKES[sign]}: data cover {covered}, the check needs -{need:.1f}..{need:.1f} mm "
                            f"({rules.min_stroke_fraction:.0%} of ±{rules.stroke_mm:g} mm)")
            continue
        gaps = np.diff(pos)
        i = int(np.argmax(gaps)) if gaps.size else 0
        if gaps.size and gaps[i] > rules.max_gap_mm:
            problems.append(f"{_STROKES[sign]}: no data for {gaps[i]:.1f} mm after {pos[i]:.1f} mm "
                            f"(at most {rules.max_gap_mm:.2f} mm allowed)")
    return "; ".join(problems)


def _check_source(source: str) -> None:
    if source != "measured" and not (source.startswith("predicted:") and len(source) > len("predicted:")):
        raise ValueError(f"source must be 'measured' or 'predicted:<model version>', got {source!r}")
