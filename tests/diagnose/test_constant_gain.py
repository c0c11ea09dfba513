"""Issue 13, part 2: the constant gain on a channel's prediction, fitted without regression dilution
and reported as model form.

The baseline is the prediction from the CMM's values, which carry the CMM's per-space error; the
bench is generated independently of that: its yoke travel and roll follow (1 + g) × the prediction
from the TRUE rack (the generator's truth), the sensor noise kept. Graded against that truth.
"""

from __future__ import annotations

import numpy as np
import pytest

from rackqc.pipeline.diagnose import diagnose
from rackqc.pipeline.diagnose.diagnosis import prepare
from rackqc.pipeline.diagnose.fit import fit_model
from rackqc.pipeline.diagnose.model_form import rack_gain_dilution
from rackqc.sample_data.plant import generate_plant

from diagnose.rates import with_gain   # tests/diagnose/rates.py: the gain rows' generator

#: Clean gear sets for the bias: 2 channels each, so the mean of 2·N z-scores has σ 1/√(2N).
N_CLEAN = 48
#: |mean z| allowed: 3.1 σ of the mean of 96 z-scores (0.32). Corrected, 48 clean gear sets of three
#: seeds read +0.02 to +0.11; uncorrected −0.61 to −0.88 (a scratch run of both fits, seeds 101, 202, 303).
BIAS_LIMIT = 3.1 / np.sqrt(2 * N_CLEAN)
#: Gear sets with the gain added, and the misses allowed among them. The rate measured is 39 of 40
#: (+30 %, rates.py --sets 40 --seed 777) and 20 of 20 (seed 48962): at 97.5 %, 3 misses of 8 happen
#: once in 1,300 sessions. With 4 and one miss allowed, session 4292910953 failed on 2 of 4 (its
#: GS26-00001 and -00004: g read 0.26 and 0.21, ΔBIC −7.4 and −3.2 with σ_s profiled; 10 of 12 found).
N_GAIN = 8
MISSES_ALLOWED = 2
GAINS = (0.3, -0.3)
CHANNELS = {"yoke_position": "yoke", "rack_roll": "roll"}


@pytest.fixture(scope="module")
def clean_cases(tmp_path_factory, read_plant, seed_for):
    seed = seed_for("constant_gain", str(N_CLEAN))
    out = tmp_path_factory.mktemp("constant_gain")
    generate_plant(out, N_CLEAN, seed)
    return read_plant(out, seed)


def test_the_constant_gain_reads_zero_on_clean_gear_sets(clean_cases):
    """Fitted alone on each clean gear set, the gain's z-score g/σ averages zero (the uncorrected fit
    read −0.96 σ on the yoke: the prediction's own CMM error diluted it)."""
    z = []
    for case in clean_cases:
        dilution = rack_gain_dilution(case.product, case.rack)
        problem = prepare(case.run, case.product, case.rack, case.prediction(), [], model_form=True,
                          dilution=dilution)
        for short in CHANNELS.values():
            name = f"model_form:gain:{short}"
            fit = fit_model(problem, [name]).fits[name]
            z.append(fit.params["g"] / fit.stderr["g"])
    assert len(z) >= 2 * (N_CLEAN - 2)
    assert abs(np.mean(z)) < BIAS_LIMIT, f"{clean_cases[0].label()}: mean z {np.mean(z):.2f}, {np.round(z, 2)}"


def test_no_gain_is_reported_on_clean_gear_sets(clean_cases):
    for case in clean_cases[:8]:
        d = diagnose(case.run, case.product, case.rack, case.prediction())
        assert d.missing == () and not [u for u in d.unexplained if u.domain == "model_form"], \
            f"{case.label()}: {d.missing}, {[u.description for u in d.unexplained]}"


@pytest.mark.parametrize("gain", GAINS)
def test_a_30_percent_gain_is_reported_as_model_form_and_no_effect_is_concluded(clean_cases, gain):
    found = []
    for case in clean_cases[:N_GAIN]:
        d = diagnose(with_gain(case, gain).run, case.product, case.rack, case.prediction())
        assert d.missing == (), f"{case.label()}: a {gain:+.0%} gain taken for {d.missing}"
        gains = [u for u in d.unexplained if u.domain == "model_form" and u.detail["term"] == "gain"]
        for u in gains:
            assert f"gain of {1 + u.detail['params']['g']:.3g}" in u.description
            if u.channel == "rack_roll":
                # Within a third of the gain: its σ is 0.06-0.08 here (the selection's σ_s, inflated by the gain).
                assert u.detail["params"]["g"] == pytest.approx(gain, abs=0.1), f"{case.label()}: {u}"
        found.append(bool(gains))
    # +30 %: 8 of 20 before the second look with σ_s profiled, 20 of 20 after (rates.py, docs/diagnosis.md).
    assert sum(found) >= N_GAIN - MISSES_ALLOWED, f"{clean_cases[0].label()}: the {gain:+.0%} gain found in {found}"
