"""Issue 13, part 7: the rates of docs/diagnosis.md's table as tests, on fresh seeds every session.

A CI run affords a few gear sets per scenario, so each test asserts what that many can show
soundly: the issue's rate p (≤ 2 % wrongly concluded, ≥ 90 % found) is rejected only when the count
seen would happen with probability below 0.1 % if the rate were exactly p (a binomial tail). With 8
gear sets that allows 2 wrong conclusions and 4 misses; the table (50 a row) is the measurement,
this the guard that a change does not break it. Graded against the generator's truth (rates.grade).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from scipy.stats import binom

from rackqc.pipeline.diagnose import diagnose, diagnose_population
from rackqc.sample_data.plant import generate_plant


def _rates_script():
    """tests/diagnose/rates.py as a module, without putting its folder on sys.path (where its
    conftest.py would then answer ``import conftest`` for tests/conftest.py)."""
    spec = importlib.util.spec_from_file_location("rackqc_rates_script", Path(__file__).parent / "rates.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


grade = _rates_script().grade

N_SETS = 8
ALPHA = 1e-3


def allowed(n: int, rate: float) -> int:
    """The largest count of n consistent with ``rate`` at the ALPHA level: P(X > k) < ALPHA."""
    return int(binom.isf(ALPHA, n, rate))


@pytest.mark.slow
@pytest.mark.parametrize("name, plant", [
    ("clean", {}),
    ("model error: position_shift", {"model_errors": ("position_shift",)}),
    ("model error: engagement_shape", {"model_errors": ("engagement_shape",)}),
    ("AR(1) yoke noise φ 0.99, σ 0.2 µm", {"coloured_noise": {"yoke_position": (0.99, 0.2)}}),
    # The slowest the issue asks for, at the white noise's size, on each channel: 3 and 4 of 200 in
    # docs/diagnosis.md's rates (four seeds of 50, "Noise read again").
    ("AR(1) yoke noise φ 0.999, σ 0.4 µm", {"coloured_noise": {"yoke_position": (0.999, 0.4)}}),
    ("AR(1) roll noise φ 0.999, σ 0.0006°", {"coloured_noise": {"rack_roll": (0.999, 0.0006)}}),
])
def test_a_wrong_model_or_coloured_noise_concludes_no_catalogue_effect_and_the_floor_is_the_truths(
        name, plant, tmp_path, read_plant, seed_for):
    seed = seed_for("rates", name)
    generate_plant(tmp_path, N_SETS, seed, **plant)
    cases = read_plant(tmp_path, seed)
    reports = [diagnose(c.run, c.product, c.rack, c.prediction()) for c in cases]
    grades = [(c.gear_set, grade(name, plant, c, d)) for c, d in zip(cases, reports)]
    n = len(grades)
    wrong = [s for s, g in grades if g["false"]]
    assert len(wrong) <= allowed(n, 0.02), f"seed {seed}, {name}: a catalogue effect in {wrong} of {n}"
    missed = [s for s, g in grades if "found" in g and not g["found"]]
    assert len(missed) <= allowed(n, 0.10), f"seed {seed}, {name}: the model-form finding missed in {missed}"
    floors = [s for s, g in grades if not g["floor"]]
    assert len(floors) <= allowed(n, 0.02), f"seed {seed}, {name}: floors beyond ±20 % of the truth in {floors}"
    if "model_errors" not in plant:     # a right baseline's gains scatter as their errors say
        assert population_gains(reports) == [], f"seed {seed}, {name}: the population warns of a gain"


def population_gains(reports) -> list[dict]:
    """The population's gain warnings over the reports as one group."""
    return [w for w in diagnose_population(reports).groups[0]["warnings"] if w["kind"] == "model_gain"]


#: Gear sets of the gain test. Resampling one plant's 40 fitted gains, 8 would find the gain in 97 %
#: and 12 in 99.98 %; but plants differ (one session seed's, gains drawn near 5 %, gave p = 0.004 at
#: 12), so 24, which 12 of 12 session seeds passed.
N_GAIN_SETS = 24


@pytest.mark.slow
def test_a_gain_error_below_one_runs_reach_is_what_the_population_warns_of(tmp_path, read_plant, seed_for):
    """The sample plant's gain model error (5-10 %, either sign, drawn per gear set) is 1-4 σ of one
    run's fitted gain: a run cannot conclude it, and must not blame the catalogue for it; the gear sets
    together show it, as a population warning of a gain on a channel (docs/diagnosis.md, "Population")."""
    plant = {"model_errors": ("gain",)}
    seed = seed_for("rates", "population gain")
    generate_plant(tmp_path, N_GAIN_SETS, seed, **plant)
    cases = read_plant(tmp_path, seed)
    reports = [diagnose(c.run, c.product, c.rack, c.prediction()) for c in cases]
    wrong = [c.gear_set for c, d in zip(cases, reports) if grade("gain", plant, c, d)["false"]]
    assert len(wrong) <= allowed(len(cases), 0.02), f"seed {seed}: a catalogue effect in {wrong}"
    warned = population_gains(reports)
    assert warned, f"seed {seed}: no population gain warning; fitted gains {[r.to_dict()['gains'] for r in reports]}"
    assert all("probably the baseline model" in w["description"] for w in warned)


def test_the_binomial_margin_is_what_the_docstring_says():
    assert allowed(8, 0.02) == 2 and allowed(8, 0.10) == 4
    assert binom.sf(allowed(8, 0.02), 8, 0.02) < ALPHA <= binom.sf(allowed(8, 0.02) - 1, 8, 0.02)
