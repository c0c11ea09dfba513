"""Issue 13, part 5: slowly correlated sensor noise is estimated from the run and not taken for an effect."""

from __future__ import annotations

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.pipeline.diagnose import diagnose
from rackqc.pipeline.diagnose.coloured import CLEAR, ColouredNoise, estimate_coloured, inflation
from rackqc.sample_data.design import DEFAULT_PRODUCT
from rackqc.sample_data.hidden import ar1_noise
from rackqc.sample_data.plant import generate_plant


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics.rack_drive(DEFAULT_PRODUCT, stroke_mm=75.0, speed_mm_s=5.0, rate_hz=100.0)


def test_the_stroke_difference_finds_the_ar1_noise_and_ignores_what_is_locked_to_the_rack(kin):
    rng = np.random.default_rng(4)
    s = kin.rack_position_mm
    locked = 5.0 * np.sin(2 * np.pi * s / 48.0) + 2.0 * np.round(s / 7.0)      # a runout-like line, steps
    friction = 3.0 * kin.direction
    white = rng.normal(0.0, 0.4, len(s))
    found = estimate_coloured(locked + friction + white + ar1_noise(0.99, 0.3, len(s), rng), s, kin.direction, 0.4)
    assert found is not None and 0.98 < found.phi < 0.996 and 0.24 < found.sigma < 0.36, found
    # White noise and anything the two strokes share: nothing coloured.
    assert estimate_coloured(locked + friction + rng.normal(0.0, 0.4, len(s)), s, kin.direction, 0.4) is None


def test_inflation_is_large_for_a_slow_contribution_and_none_for_a_fast_one(kin):
    noise = ColouredNoise(0.99, 0.4)
    slow = kin.time_s.astype(float)                                            # a drift
    assert inflation(slow, noise, 0.4) == pytest.approx(1 + (1 + 0.99) / (1 - 0.99), rel=0.1)
    fast = np.cos(np.pi * np.arange(len(slow)))                                # alternating samples
    assert inflation(fast, noise, 0.4) == pytest.approx(1.0, abs=0.02)


@pytest.mark.slow
def test_slow_sensor_drift_below_the_white_noise_is_not_taken_for_an_effect(tmp_path, read_plant, seed_for):
    """AR(1) φ 0.99 of 0.2 µm on the yoke (0.35-0.45 µm white) made a catalogue effect in 6 of 10 clean
    gear sets before the check (tests/diagnose/rates.py --seed 1 at c50c0a8); allowed here: 1 of 6."""
    seed = seed_for("coloured", "0.99")
    generate_plant(tmp_path, 6, seed, coloured_noise={"yoke_position": (0.99, 0.2)})
    cases = read_plant(tmp_path, seed)
    diagnoses = [(c.gear_set, diagnose(c.run, c.product, c.rack, c.prediction())) for c in cases]
    claimed = [(gs, d.missing) for gs, d in diagnoses if d.missing]
    assert len(claimed) <= 1, f"seed {seed}: {claimed}"
    # Nor for the model's own form: a gain varying in time read off the slow noise on 10 of 20 clean
    # gear sets while only catalogue effects were weighed under it (rates.py --seed 48962), 0 of 20 now.
    model_form = [(gs, [u.description for u in d.unexplained if u.domain == "model_form"])
                  for gs, d in diagnoses if any(u.domain == "model_form" for u in d.unexplained)]
    assert len(model_form) <= 1, f"seed {seed}: {model_form}"


def test_the_noise_is_read_again_once_the_slow_terms_that_took_it_are_dropped(tmp_path, read_plant):
    """A known draw, not a fresh one (rates.py --sets 50 --seed 90317, the φ 0.999 yoke row, gear set 3):
    a gain in time and a friction selected beside a drift took the slow noise with them, the residual
    after the three showed AR(1) φ 0.985 of 0.21 µm, both were dropped as noise, and the drift, weighed
    under that lighter noise, was concluded. Read again from the residual without them the noise is
    φ 0.9993 of 0.44 µm (truth 0.999, 0.4), under which the drift is noise too."""
    seed = 3306064300
    generate_plant(tmp_path, 3, seed, coloured_noise={"yoke_position": (0.999, 0.4)})
    case = next(c for c in read_plant(tmp_path, seed) if c.gear_set == "GS26-00003")
    d = diagnose(case.run, case.product, case.rack, case.prediction())
    assert d.missing == (), d.missing
    drift = next(c for c in d.candidates if c.name == "thermal_drift")
    assert drift.selected is False and any("coloured sensor noise" in p for p in drift.problems), drift.problems
    # The noise named in the reason is the one read last, near the truth's slowness.
    assert any("φ 0.999" in p for p in drift.problems), drift.problems


def test_white_noise_is_seldom_read_as_coloured_and_the_rates_ar1_noise_always_is(kin, seed_for):
    """Without the flat-variogram test (coloured.WHITE_MISFIT_SHARE) white noise alone read as coloured
    in 68 % of runs, and a slow term's Δχ² was then divided by up to 60: a real effect went unconcluded.
    Now about one run in ten (expected 6-10 %; 32 of 200 would be beyond the 0.1 % tail of 10 %), and
    each AR(1) noise of rates.py on the sample plant's 0.35 µm white noise is seen in ≥ 90 % of 40."""
    rng = np.random.default_rng(seed_for("white_or_coloured"))
    s, n = kin.rack_position_mm, len(kin.rack_position_mm)
    white = [estimate_coloured(rng.normal(0.0, 0.35, n), s, kin.direction, 0.35) for _ in range(200)]
    assert sum(w is not None for w in white) <= 32, [w for w in white if w is not None]
    # Clearly coloured (what the model-form findings are weighed under): about one white run in 100.
    assert sum(w is not None and w.clarity >= CLEAR for w in white) <= 7, [w for w in white if w is not None]
    for phi, sigma in ((0.9, 0.2), (0.99, 0.2), (0.999, 0.4)):
        seen = [estimate_coloured(rng.normal(0.0, 0.35, n) + ar1_noise(phi, sigma, n, rng), s, kin.direction, 0.35)
                for _ in range(40)]
        assert sum(x is not None for x in seen) >= 36, f"AR(1) φ {phi}, σ {sigma}: seen in {sum(x is not None for x in seen)} of 40"
        if phi >= 0.99:     # 89 % and 98 % of 100 simulated runs clear (φ 0.9 at σ 0.2: 62 %)
            assert sum(x is not None and x.clarity >= CLEAR for x in seen) >= 28, f"AR(1) φ {phi}: {seen}"


@pytest.mark.parametrize("phi", [0.0, 0.3, 0.9, 0.999])
def test_the_ar1_smoothing_is_the_recursive_filter(phi):
    """Equal to scipy's lfilter (which the diagnosis does not import: scipy.signal costs ~0.7 s),
    also over series long enough that φ⁻ᵏ would overflow without the blocks."""
    from scipy.signal import lfilter

    from rackqc.pipeline.diagnose.coloured import ar1_smoothing

    f = np.random.default_rng(1).normal(size=7_000)
    np.testing.assert_allclose(ar1_smoothing(f, phi), lfilter([1.0], [1.0, -phi], f), rtol=1e-9, atol=1e-9)


def test_a_slow_term_is_weighed_under_the_slowest_noise_the_run_cannot_rule_out(kin):
    """φ 0.999 reads low within a 30 s run (0.991 on this draw): the weighing also takes the slowest φ
    whose variogram misfit is within the 95 % band of the best, and the larger inflation counts."""
    rng = np.random.default_rng(0)
    s = kin.rack_position_mm
    found = estimate_coloured(rng.normal(0.0, 0.4, len(s)) + ar1_noise(0.999, 0.4, len(s), rng), s, kin.direction, 0.4)
    assert found is not None and found.phi < 0.995 and found.slowest is not None, found
    slow_phi, slow_sigma = found.slowest
    assert found.phi < slow_phi <= 1.0 - 2.0 / 3000 and slow_sigma > 0.5 * found.sigma, found
    drift = kin.time_s.astype(float)
    at_estimate = inflation(drift, ColouredNoise(found.phi, found.sigma), 0.4)
    at_slowest = inflation(drift, ColouredNoise(slow_phi, slow_sigma), 0.4)
    assert inflation(drift, found, 0.4) == pytest.approx(max(at_estimate, at_slowest))
    assert at_slowest > 1.5 * at_estimate, (at_estimate, at_slowest)


def test_the_variogram_fit_of_every_phi_at_once_is_the_least_squares_fit_of_each():
    """The closed-form 2 × 2 solve over the whole φ grid agrees with numpy's lstsq one φ at a time."""
    from rackqc.pipeline.diagnose.coloured import LAGS, _fit_variogram, _phi_grid

    lags = np.array(LAGS, float)
    rng = np.random.default_rng(3)
    gamma = 0.3 + 0.05 * (1.0 - 0.995 ** lags) + rng.normal(0.0, 0.002, len(lags))
    phis = _phi_grid(1.0 - 2.0 / 3000)
    fits = _fit_variogram(phis, np.ones(len(lags)), 1.0 - phis[:, None] ** lags[None, :], gamma)
    assert len(fits) > 10
    for misfit, phi, v in fits:
        design = np.column_stack([np.ones(len(lags)), 1.0 - phi ** lags])
        (white, sigma2), *_ = np.linalg.lstsq(design, gamma, rcond=None)
        assert sigma2 == pytest.approx(v, rel=1e-9, abs=1e-15) and white >= 0
        assert float(np.sum((design @ (white, sigma2) - gamma) ** 2)) == pytest.approx(misfit, rel=1e-7, abs=1e-18)


@pytest.mark.parametrize("phi", [0.5, 0.99, 0.999])
def test_the_detrended_variograms_are_those_of_the_projected_covariance(phi):
    """The closed forms of coloured.detrended_variograms against the covariance written out: the
    stroke difference's white part I and AR(1) part R − g gᵀ, a line in the sample index removed."""
    from rackqc.pipeline.diagnose.coloured import detrended_variograms

    n, lags = 400, np.array([5, 10, 20, 50, 100])
    gap = 0.5 * np.abs((2 * n + 10 - np.arange(n)) - np.arange(n))        # up first, turn after the last
    white, coloured = detrended_variograms(np.array([phi]), lags, gap)
    k = np.arange(n, dtype=float)
    x = np.stack([np.ones(n), k], axis=1)
    m = np.eye(n) - x @ np.linalg.inv(x.T @ x) @ x.T

    def variogram(c):
        return np.array([np.mean(np.diag(c)[t:] + np.diag(c)[:-t] - 2 * np.diag(c, t)) / 2 for t in lags])

    r = phi ** np.abs(k[:, None] - k[None, :])
    g = phi ** gap
    np.testing.assert_allclose(white, variogram(m), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(coloured[0], variogram(m @ (r - np.outer(g, g)) @ m), rtol=1e-8, atol=1e-12)


def test_the_slowest_noise_is_read_near_its_size_now_that_the_line_removed_is_modelled(kin, seed_for):
    """φ 0.999 of 0.4 µm on 0.35 µm white: what weighs a slow term, σ_c²/(1 − φ), read 106 at the
    median of 100 draws under the slowest allowed noise (27.6 at the estimate) when the variogram's
    model ignored the line removed and the strokes' shared noise at the turn; the truth is 160. With
    both modelled, 214 and 91 (docs/diagnosis.md, "The slowest noise ..."). Asked here: at least
    0.8 × the truth's under the slowest allowed, over 60 fresh draws."""
    rng = np.random.default_rng(seed_for("slowest_noise_size"))
    s, n = kin.rack_position_mm, len(kin.rack_position_mm)
    weights = []
    for _ in range(60):
        found = estimate_coloured(rng.normal(0.0, 0.35, n) + ar1_noise(0.999, 0.4, n, rng), s, kin.direction, 0.35)
        assert found is not None, "AR(1) φ 0.999 of 0.4 µm read as white"
        phi, sigma = found.slowest or (found.phi, found.sigma)
        weights.append(sigma ** 2 / (1.0 - phi))
    assert np.median(weights) >= 0.8 * 0.4 ** 2 / (1.0 - 0.999), np.median(weights)


@pytest.mark.parametrize("down_first", [False, True])
def test_the_strokes_time_apart_is_read_from_the_samples_whichever_stroke_comes_first(down_first, monkeypatch):
    """The gap of coloured.estimate_coloured: half the samples between the two strokes' readings of a
    position, 0.5 at the turn and growing by one a sample away from it, in run samples (``sample``),
    so a channel that skips samples keeps the run's times."""
    from rackqc.pipeline.diagnose import coloured

    seen = []
    real = coloured._detrended_cached
    monkeypatch.setattr(coloured, "_detrended_cached",
                        lambda phi_max, lags, gap: seen.append(np.frombuffer(gap, float)) or real(phi_max, lags, gap))
    n = 6400
    up = np.linspace(0.0, 80.0, n // 2)
    s = np.concatenate([up[::-1], up] if down_first else [up, up[::-1]])
    direction = np.concatenate([-np.ones(n // 2), np.ones(n // 2)] if down_first else [np.ones(n // 2), -np.ones(n // 2)])
    coloured.estimate_coloured(np.zeros(n), s, direction, 1.0)
    gap = seen[0]
    assert gap.min() == pytest.approx(0.5) and np.allclose(np.abs(np.diff(gap)), 1.0)
    # The same run with every sample's index doubled (a channel read every other sample): twice the gap.
    coloured.estimate_coloured(np.zeros(n), s, direction, 1.0, sample=2.0 * np.arange(n))
    np.testing.assert_allclose(seen[1], 2.0 * gap)
