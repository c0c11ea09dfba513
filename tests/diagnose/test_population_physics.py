"""Issue 13, part 4: a pinion effect the whole population shares, at one size, is a model error; so are
gains that scatter across a group's runs beyond their standard errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from rackqc.pipeline.diagnose.population import diagnose_population


def report(serial: str, missing: dict[str, float], station: str = "EOL-1") -> dict:
    """A diagnosis report as to_dict gives it, reduced to what the population reads."""
    candidates = [{"effect": name, "params": {"e": size, "psi": 10.0}, "amplitude_params": ["e"],
                   "units": {"e": "um", "psi": "deg"}} for name, size in missing.items()]
    return {"gear_set": serial, "missing": list(missing), "candidates": candidates, "unexplained": [],
            "meta": {"station": station}}


def test_a_pinion_effect_at_one_size_in_most_gear_sets_is_flagged_as_a_model_error():
    steady = [report(f"S{i}", {"pinion_runout": 3.0 + 0.1 * (i % 3)}) for i in range(8)]
    group = diagnose_population(steady, by="station").groups[0]
    assert [w["effect"] for w in group["warnings"]] == ["pinion_runout"]
    assert "probably the baseline model" in group["warnings"][0]["description"]


def test_independent_pinions_or_a_few_gear_sets_are_not_flagged():
    spread = [report(f"S{i}", {"pinion_runout": 5.0 + 2.0 * i}) for i in range(8)]       # 5-19 µm
    assert diagnose_population(spread, by="station").groups[0]["warnings"] == []
    few = [report(f"S{i}", {"pinion_runout": 3.0}) for i in range(8)]
    few = few[:2] + [report(f"T{i}", {}) for i in range(6)]                              # 2 of 8
    assert diagnose_population(few, by="station").groups[0]["warnings"] == []
    bench = [report(f"S{i}", {"yoke_friction": 3.0}) for i in range(8)]                  # not pinion-locked
    assert diagnose_population(bench, by="station").groups[0]["warnings"] == []


def gains(serial: str, yoke: tuple[float, float], roll: tuple[float, float], unexplained=(), station="EOL-1") -> dict:
    """A report reduced to what the population's gain test reads: each channel's constant gain (g, σ)."""
    return {"gear_set": serial, "missing": [], "candidates": [], "meta": {"station": station},
            "gains": {"yoke": {"g": yoke[0], "stderr": yoke[1]}, "roll": {"g": roll[0], "stderr": roll[1]}},
            "unexplained": [{"channel": ch, "domain": "position"} for ch in unexplained]}


def test_gains_each_run_cannot_conclude_are_seen_by_the_group():
    """The sample plant's gain model error, 5-10 % with either sign, is 2-4 σ of one run's roll gain
    (σ 0.027): no run concludes it, eight runs together do, and on the roll alone."""
    sizes = [0.07, -0.09, 0.06, -0.08, 0.10, -0.05, 0.07, -0.06]
    group = diagnose_population([gains(f"S{i}", (0.0, 0.05), (g, 0.027)) for i, g in enumerate(sizes)]).groups[0]
    [warning] = group["warnings"]
    assert warning["kind"] == "model_gain" and warning["channel"] == "roll" and warning["n_sets"] == 8
    assert warning["rms_z"] == pytest.approx(np.sqrt(np.mean(np.square(np.array(sizes) / 0.027))))
    assert warning["p_scatter"] == pytest.approx(chi2.sf(np.sum(np.square(np.array(sizes) / 0.027)), 8))
    # The spread beyond the standard errors: √(mean g² − σ²), 7.3 % here.
    assert warning["gain_rms_excess"] == pytest.approx(np.sqrt(np.mean(np.square(sizes)) - 0.027 ** 2))
    assert "roll follows the prediction with a gain" in warning["description"]
    # One sign for all: the weighted mean is off zero as well.
    same = diagnose_population([gains(f"S{i}", (0.0, 0.05), (0.06, 0.027)) for i in range(8)]).groups[0]
    assert same["warnings"][0]["gain_mean"] == pytest.approx(0.06) and same["warnings"][0]["p_mean"] < 1e-4


def test_gains_as_their_errors_say_or_few_or_shown_by_their_own_runs_are_not_flagged():
    rng = np.random.default_rng(7)
    right = [gains(f"S{i}", (rng.normal(0, 0.05), 0.05), (rng.normal(0, 0.027), 0.027)) for i in range(40)]
    assert diagnose_population(right).groups[0]["warnings"] == []
    few = [gains(f"S{i}", (0.0, 0.05), (0.1, 0.027)) for i in range(4)]               # 4 < MIN_SETS
    assert diagnose_population(few).groups[0]["warnings"] == []
    # A run that shows something on the roll reports it itself: the group's test leaves it out.
    shown = right[:8] + [gains("T", (0.0, 0.05), (0.5, 0.027), unexplained=["roll"])]
    assert diagnose_population(shown).groups[0]["warnings"] == []
    assert diagnose_population(right[:8] + [gains("T", (0.0, 0.05), (0.5, 0.027))]).groups[0]["warnings"]
    # A gain the run could not fit (None, NaN) is left out, not a warning of NaNs.
    unfitted = right[:8] + [gains(f"U{i}", (float("nan"), 0.05), (float("nan"), 0.027)) for i in range(8)]
    assert diagnose_population(unfitted).groups[0]["warnings"] == []
