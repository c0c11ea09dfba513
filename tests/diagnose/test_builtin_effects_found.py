"""Proof: every built-in effect hidden alone is named first, sized within 15 %, and adding it fixes the error.

The issue's criteria, literally, on fresh plants (seed in the report header and
in every message; conftest) read back with the real readers, diagnosed against
the baseline from the CMM report each run should use, as in production:

- the diagnosis names the hidden effect first, and nothing else;
- every amplitude parameter is within 15 % of the truth (compared in the
  file's frame, as truth.json gives it; for a per-tooth pattern, *each tooth*
  within 15 % of the pattern's amplitude, its largest |tooth|);
- after adding the named effect, the out-of-sample RMS of every channel is
  within 1.5 × its noise floor, and lower than without it on every channel the
  effect acts on.

No run is exempt. The same runs against the true rack geometry (a CMM without
scatter) check the method itself: every amplitude within 5 %.

The generator's effect sizes are chosen so that this holds at
every mesh phase (rackqc/sample_data/hidden.py; docs/diagnosis.md, "How small an effect
it can find"); what lies below that floor is tested as a limit in
test_detection_limit.py.
"""

from __future__ import annotations

import pytest

from rackqc.effects.builtin import BUILTIN_EFFECTS
from rackqc.pipeline.diagnose import diagnose

N_SETS = 3


@pytest.mark.parametrize("effect", sorted(BUILTIN_EFFECTS))
def test_hidden_alone_is_named_first_sized_within_15_percent_and_adding_it_fixes_the_error(
        effect, plant_cases, amplitude_errors, check_out_of_sample):
    for case in plant_cases((effect,), N_SETS):
        d = diagnose(case.run, case.product, case.rack, case.prediction())
        assert d.missing == (effect,) and d.candidates[0].name == effect, \
            f"{case.label()}: hid {effect}, mesh phase {d.mesh_phase:.3f}, diagnosis says missing {d.missing}"
        found = d.candidates[0]
        for param, error, allowed in amplitude_errors(found, case.truth["effects"][effect]):
            assert error <= allowed, \
                f"{case.label()}: {effect}.{param} off by {error:.4g} > 15 % = {allowed:.4g} " \
                f"(σ {found.stderr[param]:.3g}, mesh phase {d.mesh_phase:.3f})"
        check_out_of_sample(case, (effect,), d)


@pytest.mark.parametrize("effect", sorted(BUILTIN_EFFECTS))
def test_with_the_exact_rack_every_amplitude_is_within_5_percent(effect, plant_cases, amplitude_errors):
    """The method itself, without the CMM report's scatter (docs/diagnosis.md, "Limits"): the same runs
    against the baseline of the true rack geometry."""
    for case in plant_cases((effect,), N_SETS):
        d = diagnose(case.run, case.product, case.exact_rack, case.prediction(exact=True))
        assert d.missing == (effect,) and d.candidates[0].name == effect, \
            f"{case.label()}: exact rack, hid {effect}, diagnosis says missing {d.missing}"
        for param, error, allowed in amplitude_errors(d.candidates[0], case.truth["effects"][effect], 0.05):
            assert error <= allowed, f"{case.label()}: exact rack, {effect}.{param} off by {error:.4g} > 5 %"
