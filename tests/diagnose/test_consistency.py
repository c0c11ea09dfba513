"""Issue 13, part 3: a concluded pinion-locked effect must repeat every revolution.

A runout is added to a clean generated gear set's yoke travel, once at one size over the whole run and
once with a size that changes along the rack (what no pinion does); graded against that truth.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rackqc.effects.base import EffectContext
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.pipeline.diagnose import diagnose
from rackqc.pipeline.diagnose.consistency import (
    REPEAT_SHARE,
    repeat_variance,
    revolution_segments,
    segment_disagreement,
)
from rackqc.sample_data.plant import generate_plant


@pytest.fixture(scope="module")
def clean_case(tmp_path_factory, read_plant, seed_for):
    seed = seed_for("consistency")
    out = tmp_path_factory.mktemp("consistency")
    generate_plant(out, 2, seed)
    return read_plant(out, seed)[0]


def with_runout(case, e_um):
    """The case with a runout of ``e_um`` (a number, or one per sample) added to its yoke travel."""
    effect = for_product(BUILTIN_EFFECTS["pinion_runout"], case.product)
    ctx = EffectContext(case.run.kinematics, case.product, case.rack, case.prediction().channels())
    unit = effect.contribution(ctx, {"e": 1.0, "psi": 40.0})["yoke_position"]
    measured = dict(case.run.measured) | {"yoke_position": case.run.measured["yoke_position"] + e_um * unit}
    return replace(case.run, measured=measured)


def test_a_runout_of_one_size_passes_its_revolution_check(clean_case):
    d = diagnose(with_runout(clean_case, 12.0), clean_case.product, clean_case.rack, clean_case.prediction())
    assert d.missing == ("pinion_runout",), f"{clean_case.label()}: {d.missing}"
    runout = next(c for c in d.candidates if c.name == "pinion_runout")
    assert not [p for p in runout.problems if "revolutions" in p], runout.problems


def test_a_runout_whose_size_changes_along_the_rack_is_not_plausible_and_says_why(clean_case):
    s = clean_case.run.kinematics.rack_position_mm
    e = np.where(s < np.median(s), 8.0, 20.0)                  # no pinion does this
    d = diagnose(with_runout(clean_case, e), clean_case.product, clean_case.rack, clean_case.prediction())
    assert "pinion_runout" not in d.missing, f"{clean_case.label()}: {d.missing}"
    runout = next(c for c in d.candidates if c.name == "pinion_runout")
    words = [p for p in runout.problems if "differs between revolutions" in p]
    if not runout.selected and not words:
        # On some plants (3 of 40 session seeds, e.g. 19) the model form's engagement shape and a yoke-only
        # position shift are selected first and the runout left is not significant: then nothing is
        # concluded and the yoke's pinion-locked structure must be reported as unexplained instead.
        locked = [u for u in d.unexplained if u.channel == "yoke_position" and u.domain == "pinion_angle"]
        assert locked, f"{clean_case.label()}: {runout.problems}; {[(u.domain, u.description) for u in d.unexplained]}"
        return
    assert words and not runout.plausible, f"{clean_case.label()}: {runout.problems}"
    assert "pinion_runout's e differs between revolutions" in words[0] and "um" in words[0], words[0]


def test_segments_are_one_revolution_wide_and_the_chi2_counts_what_differs():
    s = np.linspace(-75.0, 75.0, 1501)
    seg = revolution_segments(s, 46.0)
    assert set(seg) == {0, 1, 2}                               # 150 mm: 3.26 revolutions, the last part joins
    cov = [np.eye(1) * 0.01] * 3
    assert segment_disagreement([np.array([1.0])] * 3, cov) == (pytest.approx(0.0), 2)
    chi2, dof = segment_disagreement([np.array([1.0]), np.array([1.0]), np.array([1.3])], cov)
    assert dof == 2 and chi2 == pytest.approx(6.0)             # mean 1.1: (0.1² + 0.1² + 0.2²)/0.01


def test_the_revolutions_may_differ_by_a_share_of_the_effects_size_per_unit():
    """REPEAT_SHARE of the largest |amplitude| of the same unit, squared, beside each revolution's
    errors; a parameter of another unit gets its own unit's share (a term with µm and degrees)."""
    from types import SimpleNamespace

    from rackqc.effects.base import Parameter

    term = SimpleNamespace(parameters=(Parameter("a", "um", 0, -50, 50, amplitude=True),
                                       Parameter("phase", "deg", 0, 0, 360),
                                       Parameter("b", "um", 0, -50, 50, amplitude=True),
                                       Parameter("tilt", "deg", 0, -1, 1, amplitude=True)))
    got = repeat_variance(term, [0, 2, 3], {"a": 4.0, "phase": 100.0, "b": -10.0, "tilt": 0.02})
    assert got == pytest.approx([(REPEAT_SHARE * 10.0) ** 2] * 2 + [(REPEAT_SHARE * 0.02) ** 2])


def test_a_large_pitch_pattern_is_not_refused_for_a_mismatch_of_a_few_percent(tmp_path, read_plant):
    """A known draw, not a fresh one (the fresh-clone CI of 2026-12-21, session seed 1808378448): a
    16.6 µm pitch pattern hidden alone was refused for one tooth reading 8.9 ± 0.2 µm in one revolution
    and 7.9 ± 0.2 µm in another (χ² 41.9 on 12 dof, where 32.9 is the 0.1 % point); each revolution's
    fit is right to its noise, the linear pattern is not right to 0.2 µm in 17. With 5 % of the
    pattern allowed beside the errors it is named; the runout of 8 and 20 µm above is still refused."""
    seed = 2951356553
    generate_plant(tmp_path, 1, seed, hidden=("pinion_pitch",))
    case = read_plant(tmp_path, seed)[0]
    d = diagnose(case.run, case.product, case.rack, case.prediction())
    assert d.missing == ("pinion_pitch",), [(c.name, c.problems) for c in d.candidates if c.problems]
