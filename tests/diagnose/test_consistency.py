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
from rackqc.pipeline.diagnose.consistency import revolution_segments, segment_disagreement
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
