"""The documented limit, tested as a limit: per-tooth patterns on a mesh in phase with the rack.

At mesh phase 0 a pinion tooth's node falls on a tooth-space centre, where the
CMM report's own per-space error enters the baseline, so a per-tooth pattern is
told from that scatter only by repeating every revolution (3.3 times a stroke):
its teeth are typically five to seven times less precise than at phase 0.5
(docs/diagnosis.md, "How small an effect it can find"). The proof plants draw
mesh phases at random; here the worst one is forced, so that

- the generator's patterns are shown to clear it (named first, every tooth
  within 15 %) rather than left to the chance of a draw near 0;
- a pattern below the floor (the 3 µm of a good pinion) is what the method
  cannot size: its error bars say so, its shape is still seen (correlation
  with the truth > 0.8), and nothing else is claimed in its place.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rackqc.effects.base import EffectContext
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.pipeline.diagnose import diagnose
from rackqc.sample_data.plant import generate_plant

PER_TOOTH = ("pinion_pitch", "pinion_helix")
N_SETS = 2


def phased_cases(read_plant, seed_for, tmp_path, hidden, phase):
    """The same plant (racks, CMM reports, effects, noise) with its rack drives meshing at ``phase``."""
    seed = seed_for("mesh_phase", *hidden)
    out = tmp_path / f"plant_{phase}"
    generate_plant(out, N_SETS, seed, hidden=hidden, mesh_phase=phase)
    return read_plant(out, seed)


def median_stderr(candidate) -> float:
    return float(np.median([candidate.stderr[a] for a in candidate.amplitudes]))


@pytest.mark.parametrize("effect", PER_TOOTH)
def test_the_generators_patterns_clear_the_in_phase_floor(effect, read_plant, seed_for, tmp_path,
                                                          amplitude_errors):
    stderr = {}
    for phase in (0.0, 0.5):
        for case in phased_cases(read_plant, seed_for, tmp_path, (effect,), phase):
            d = diagnose(case.run, case.product, case.rack, case.prediction())
            assert d.mesh_phase == pytest.approx(phase, abs=1e-3), case.label()
            assert d.missing == (effect,) and d.candidates[0].name == effect, \
                f"{case.label()}: mesh phase {phase}, hid {effect}, missing {d.missing}"
            for param, error, allowed in amplitude_errors(d.candidates[0], case.truth["effects"][effect]):
                assert error <= allowed, f"{case.label()}: mesh phase {phase}, {effect}.{param} off by {error:.3g}"
            stderr.setdefault(case.gear_set, {})[phase] = median_stderr(d.candidates[0])
    # The same rack and pattern, only the mesh phase differs: phase 0 is the worse, typically by 5–7 ×,
    # by less (1.8 × seen) where the in-phase fit takes part of the rack's scatter for pattern and so
    # under-reads it (docs/diagnosis.md).
    for gear_set, by_phase in stderr.items():
        assert by_phase[0.0] > by_phase[0.5], f"{gear_set}: per-tooth σ by mesh phase {by_phase}"


def test_a_pattern_below_the_in_phase_floor_is_not_sized_and_not_mistaken(read_plant, seed_for, tmp_path):
    """A 3 µm pinion pitch pattern, added to clean in-phase runs: its shape is seen, its size is not."""
    rng = np.random.default_rng(seed_for("below_floor"))
    for case in phased_cases(read_plant, seed_for, tmp_path, (), 0.0):
        effect = for_product(BUILTIN_EFFECTS["pinion_pitch"], case.product)
        teeth = rng.normal(size=case.product.pinion.teeth)
        teeth = 3.0 * (teeth - teeth.mean()) / np.abs(teeth - teeth.mean()).max()
        true = {effect.param_name(k): v for k, v in enumerate(teeth)}
        baseline = case.prediction()
        added = effect.contribution(EffectContext(case.run.kinematics, case.product, case.rack, baseline.channels()), true)
        measured = dict(case.run.measured, yoke_position=case.run.measured["yoke_position"] + added["yoke_position"])
        d = diagnose(dataclasses.replace(case.run, measured=measured), case.product, case.rack, baseline)

        assert set(d.missing) <= {"pinion_pitch"}, f"{case.label()}: a 3 µm pattern taken for {d.missing}"
        fit = next(c for c in d.candidates if c.name == "pinion_pitch")
        sigma = np.array([fit.stderr[p] for p in true])
        assert np.all(0.15 * 3.0 < 4 * sigma), f"{case.label()}: σ {sigma} claims a precision the data lack"
        fitted = np.array([fit.params[p] for p in true])
        shape = np.corrcoef(fitted, teeth)[0, 1]
        assert shape > 0.8, f"{case.label()}: fitted teeth {fitted} do not follow the pattern {teeth}"
