"""The diagnosis's fast numerics against the plain computation they replace (docs/performance.md, "Diagnosis").

Fits read off cached Gram matrices, REML evaluated on a batched grid, structure
domains projected on one basis each: each is checked here against the direct
dense computation of the same quantity (lstsq of the whitened system, the
likelihood from the full covariance, lstsq and matrix_rank per domain), so a
speed-up that changed an answer fails here, whatever the decision rules on top.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.effects.base import EffectContext
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.diagnose.fit import fit_model, model_residuals
from rackqc.pipeline.diagnose.noise import NoiseModel, _criterion, space_basis
from rackqc.pipeline.diagnose.problem import build_problem
from rackqc.pipeline.diagnose.structure import _best_line, _noise_share, _projection, _span

DATA = Path(__file__).parents[1] / "data"
LINEAR = ("rack_bow", "yoke_friction", "thermal_drift")


@pytest.fixture(scope="module")
def problem():
    """A yoke and roll residual with a bow, friction, a runout, CMM scatter and noise, and its problem."""
    product = read_product(DATA / "products" / "RP7-M20.toml")
    kin = Kinematics.rack_drive(product, pinion_zero_deg=77.0)
    rack = RackGeometry.perfect(product)
    ctx = EffectContext(kin, product, rack, AnalyticalModel(product).predict(rack, kin).channels())
    effects = [for_product(BUILTIN_EFFECTS[n], product) for n in sorted(BUILTIN_EFFECTS)]
    rng = np.random.default_rng(5)
    B = space_basis(rack.position_mm, kin.rack_position_mm)
    raw = {"yoke_position": 3.0 + B @ rng.normal(0, 0.8, B.shape[1]) + rng.normal(0, 0.4, len(kin.time_s)),
           "rack_roll": -0.01 + rng.normal(0, 8e-4, len(kin.time_s))}
    truth = {"rack_bow": {"bow": 12.0, "s_bow": 3.0}, "yoke_friction": {"a_yoke": 2.5, "a_roll": 0.002},
             "pinion_runout": {"e": 6.0, "psi": 40.0}}
    by_name = {e.name: e for e in effects}
    for name, given in truth.items():
        params = {p.name: given.get(p.name, p.guess) for p in by_name[name].parameters}
        for c, v in by_name[name].contribution(ctx, params).items():
            if c in raw:
                raw[c] = raw[c] + v
    return build_problem(raw, ctx, effects)


def direct_chi2(problem, fit) -> dict[str, float]:
    """χ² per channel from the residual itself (the terms evaluated exactly, whitened; the offset
    is profiled out by whitening)."""
    whitened = {c: problem.channels[c].whitener.whiten(u) for c, u in model_residuals(problem, fit).items()}
    return {c: float(w @ w) for c, w in whitened.items()}


def direct_linear_fit(problem, names) -> tuple[np.ndarray, float]:
    """β and χ² of linear terms by lstsq of the stacked whitened system, nothing cached."""
    targets, columns = [], []
    for c, ch in problem.channels.items():
        terms = [problem.terms[n] for n in names if c in problem.touched(problem.terms[n])]
        target = ch.y - sum((t.intercept[c][ch.rows] for t in terms), np.zeros(ch.n))
        targets.append(ch.whitener.whiten(target))
        block = np.zeros((ch.whitener.size, sum(len(problem.terms[n].parameters) for n in names)))
        at = 0
        for n in names:
            t, k = problem.terms[n], len(problem.terms[n].parameters)
            if c in problem.touched(t):
                block[:, at:at + k] = ch.whitener.whiten(t.columns[c][ch.rows])
            at += k
        columns.append(block)
    A, b = np.vstack(columns), np.concatenate(targets)
    beta = np.linalg.lstsq(A, b, rcond=None)[0]
    r = b - A @ beta
    return beta, float(r @ r)


def test_linear_fits_from_the_gram_equal_lstsq_of_the_whitened_system_whatever_order_terms_arrive(problem):
    # Terms reach the channels' Gram matrices in this order; the joint fits then read blocks
    # added at different times.
    for name in reversed(LINEAR):
        fit_model(problem, [name])
    for names in (list(LINEAR), ["thermal_drift", "rack_bow"], ["yoke_friction"]):
        fit = fit_model(problem, names)
        beta, chi2 = direct_linear_fit(problem, names)
        assert np.concatenate([fit.values[n] for n in names]) == pytest.approx(beta, rel=1e-7, abs=1e-12)
        assert fit.chi2 == pytest.approx(chi2, rel=1e-9)
        assert fit.chi2_by_channel == pytest.approx(direct_chi2(problem, fit), rel=1e-9)


def test_a_nonlinear_fit_reports_the_chi2_of_its_own_parameters(problem):
    fit = fit_model(problem, ["pinion_runout", "rack_bow", "yoke_friction"])
    assert fit.chi2_by_channel == pytest.approx(direct_chi2(problem, fit), rel=1e-9)
    assert fit.values["pinion_runout"][0] == pytest.approx(6.0, rel=0.1)


def dense_minus_two_log_l(y, B, X, lam, restricted):
    """−2 log L of y ~ N(Xβ, I + λBBᵀ) (constants dropped) from the full covariance."""
    V = np.eye(len(y)) + lam * B @ B.T
    Vi = np.linalg.inv(V)
    XVX = X.T @ Vi @ X
    P = Vi - Vi @ X @ np.linalg.solve(XVX, X.T @ Vi)
    value = np.linalg.slogdet(V)[1] + y @ P @ y
    return value + (np.linalg.slogdet(XVX)[1] if restricted else 0.0)


@pytest.mark.parametrize("restricted", [True, False])
def test_the_batched_likelihood_grid_equals_the_likelihood_from_the_full_covariance(restricted):
    rng = np.random.default_rng(3)
    n, spaces = 240, 12
    position = np.linspace(0, spaces - 1, n)
    B = np.maximum(0.0, 1.0 - np.abs(position[:, None] - np.arange(spaces)[None, :]))
    X = np.column_stack([np.ones(n), position, position ** 2])
    y = X @ [1.0, 0.2, -0.01] + B @ rng.normal(0, 2.0, spaces) + rng.normal(0, 1.0, n)
    criterion, _ = _criterion(y, B, X, restricted)
    grid = np.linspace(-6.0, 6.0, 7)
    batched = criterion(grid)
    assert batched == pytest.approx([criterion(float(u)) for u in grid], rel=1e-12)
    dense = [dense_minus_two_log_l(y, B, X, np.exp(u), restricted) for u in grid]
    # REML's constant (log det XᵀX) and ML's are the same at every λ: compare differences.
    assert batched - batched[0] == pytest.approx(np.array(dense) - dense[0], rel=1e-8, abs=1e-8)


def lstsq_projection(columns, r):
    Z = columns - columns.mean(axis=0)
    fitted = Z @ np.linalg.lstsq(Z, r, rcond=None)[0]
    return float(fitted @ fitted), fitted


@pytest.mark.parametrize("case", ["well_conditioned", "collinear", "one_hot"])
def test_a_domains_projection_and_noise_share_equal_lstsq_and_matrix_rank(case):
    rng = np.random.default_rng(11)
    n = 900
    columns = rng.normal(size=(n, 6))
    if case == "collinear":            # a column inside the span of two others: rank 5, the SVD path
        columns[:, 5] = columns[:, 0] - 2 * columns[:, 1]
    if case == "one_hot":              # pinion-angle bins, one of them empty: an exactly zero column
        onehot = np.zeros((n, 8))
        onehot[np.arange(n), rng.choice([0, 1, 2, 3, 5, 6, 7], n)] = 1.0
        columns = onehot[:, 1:]
    r = rng.normal(size=n)
    r -= r.mean()
    basis = np.abs(rng.normal(size=(n, 4)))
    noise = NoiseModel(0.5, 0.3, basis)
    span = _span(columns)
    Z = columns - columns.mean(axis=0)
    assert span.shape[1] == np.linalg.matrix_rank(Z)
    explained, fitted = _projection(span, r)
    expected, expected_fit = lstsq_projection(columns, r)
    assert explained == pytest.approx(expected, rel=1e-9)
    assert fitted == pytest.approx(expected_fit, rel=1e-7, abs=1e-12)
    projected = Z @ np.linalg.lstsq(Z, basis, rcond=None)[0]
    share = 0.5 ** 2 * np.linalg.matrix_rank(Z) + 0.3 ** 2 * float(np.sum(projected ** 2))
    assert _noise_share(span, noise) == pytest.approx(share, rel=1e-9)


def test_the_periodic_lines_trials_at_once_equal_one_lstsq_fit_per_trial():
    rng = np.random.default_rng(2)
    t = np.sort(rng.uniform(0, 40, 3000))
    r = 0.7 * np.sin(2 * np.pi * 1.37 * t + 0.4) + rng.normal(0, 0.5, t.size)
    r -= r.mean()
    trials = np.linspace(1.2, 1.5, 21)
    each = [lstsq_projection(np.column_stack([np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t)]), r)[0]
            for f in trials]
    explained, best = _best_line(t, trials, r)
    assert best == int(np.argmax(each))
    assert explained == pytest.approx(max(each), rel=1e-9)
    assert trials[best] == pytest.approx(1.37, abs=0.02)


def direct_shift(values, s, direction, delta_mm):
    """b(s + δ) within each stroke, from scratch: sort the stroke, interpolate, extend by the end slopes."""
    out = np.array(values, float)
    edges = np.flatnonzero(np.diff(direction) != 0) + 1
    for part in np.split(np.arange(len(values)), edges):
        ok = part[np.isfinite(out[part])]
        x, y = s[ok], out[ok]
        order = np.argsort(x)
        x, y = x[order], y[order]
        t = s[part] + delta_mm
        v = np.interp(t, x, y)
        v = np.where(t < x[0], y[0] + (t - x[0]) * (y[1] - y[0]) / (x[1] - x[0]), v)
        v = np.where(t > x[-1], y[-1] + (t - x[-1]) * (y[-1] - y[-2]) / (x[-1] - x[-2]), v)
        out[part] = np.where(np.isfinite(out[part]), v, out[part])
    return out


def test_the_position_shift_sorted_once_a_run_equals_the_shift_from_scratch_on_each_run():
    """The ``position_shift`` term sorts a run's strokes once (model_form.StrokeInterpolation); read on
    a second run (other positions, another baseline, a NaN), it must follow that run, not the first.
    Shifts inside and beyond a stroke's ends (4 mm: the end slopes)."""
    from rackqc.pipeline.diagnose.model_form import ModelForm

    product = read_product(DATA / "products" / "RP7-M20.toml")
    rack = RackGeometry.perfect(product)
    term = ModelForm("position_shift", "rack_roll")
    for zero, scale in ((77.0, 1.0), (12.0, -3.0)):
        kin = Kinematics.rack_drive(product, pinion_zero_deg=zero)
        kin = Kinematics(kin.time_s, kin.rack_position_mm * (1 + 0.01 * scale), kin.direction, kin.pinion_angle_deg)
        s = kin.rack_position_mm      # a baseline with kinks, as the model's between tooth spaces
        b = scale * (np.abs(np.sin(0.2 * s)) + 0.01 * s + 0.1 * kin.direction)
        b[len(b) // 3] = np.nan
        ctx = EffectContext(kin, product, rack, {"rack_roll": b})
        for delta in (-0.7, 0.0, 0.35, 4.0):
            got = term.contribution(ctx, {"delta": delta})["rack_roll"]
            want = direct_shift(b, s, kin.direction, delta) - b
            assert np.nanmax(np.abs(want)) > 0.1 * abs(delta) * abs(scale) or delta == 0
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.nanmax(np.abs(b)))


@pytest.mark.parametrize("labelling", ["folds", "segments"])
def test_fits_on_parts_from_per_block_gram_sums_equal_fits_on_the_restricted_problem(problem, labelling):
    """parts.problem_parts (the consistency checks' training halves and revolution segments, from
    per-block Gram sums) against Problem.restrict (each part whitened again): the same parameters,
    errors, χ², offsets and RSS, a per-tooth pinion pattern (whose mean is the offset) and a
    nonlinear term's tangent included."""
    from rackqc.pipeline.diagnose.consistency import position_folds, revolution_segments
    from rackqc.pipeline.diagnose.parts import problem_parts

    product = read_product(DATA / "products" / "RP7-M20.toml")
    s = problem.terms["rack_bow"].ctx.kinematics.rack_position_mm
    if labelling == "folds":
        labels = position_folds(s, product.transverse_pitch_mm)
        groups = [[1], [0], [0, 1]]          # each training half, and the whole run from both blocks
    else:
        labels = revolution_segments(s, product.travel_per_rev_mm)
        groups = [[k] for k in np.unique(labels)] + [[0, 2]]    # each revolution, and two together
    runout = problem.terms["pinion_runout"].linearized(np.array([6.0, 40.0]))
    terms = [problem.terms[n] for n in ("rack_bow", "yoke_friction", "pinion_pitch")] + [runout]
    parts = problem_parts(problem, labels, groups)
    for part, group in zip(parts, groups):
        want = fit_model(problem.restrict(np.isin(labels, group)), terms)
        got = fit_model(part, terms)
        for c in want.chi2_by_channel:
            assert got.chi2_by_channel[c] == pytest.approx(want.chi2_by_channel[c], rel=1e-9)
            assert got.rss(c) == pytest.approx(want.rss(c), rel=1e-9)
            assert got.offsets[c] == pytest.approx(want.offsets[c], rel=1e-9, abs=1e-12)
        for name in want.values:
            np.testing.assert_allclose(got.values[name], want.values[name], rtol=0,
                                       atol=1e-8 * np.max(np.abs(want.values[name])))
            scale = np.sqrt(np.outer(np.diag(want.fits[name].cov), np.diag(want.fits[name].cov))) + 1e-300
            np.testing.assert_allclose(got.fits[name].cov / scale, want.fits[name].cov / scale, atol=1e-8)


def test_a_nonlinear_terms_tangent_is_made_once_a_point_and_is_the_tangent_at_that_point(problem):
    """Term.linearized keeps one tangent a point (the selection, its confirmation and the checks share
    its Gram vectors); at another point it is that point's tangent."""
    runout = problem.terms["pinion_runout"]
    at = np.array([6.0, 40.0])
    first = runout.linearized(at)
    assert runout.linearized(at.copy()) is first
    other = runout.linearized(np.array([6.0, 130.0]))
    assert other is not first
    for values in (np.array([6.0, 130.0]), np.array([6.1, 130.2])):
        exact = runout.contribution(values)["yoke_position"]
        np.testing.assert_allclose(other.contribution(values)["yoke_position"], exact, atol=0.05)
    np.testing.assert_allclose(other.contribution(np.array([6.0, 130.0]))["yoke_position"],
                               runout.contribution(np.array([6.0, 130.0]))["yoke_position"], atol=1e-9)


@pytest.mark.parametrize("start", [(4.0, 10.0), (9.0, 75.0)])
def test_a_runout_screened_by_its_tangent_elsewhere_gains_what_its_exact_fit_gains(problem, start):
    """forward_select screens a nonlinear candidate by its tangent at its last exact fit. For a runout
    e·sin(θ + ψ) the tangent anywhere with e ≠ 0 spans sine and cosine, so the linear fit is the exact
    one: the same χ² (what the criterion reads), ~30° and 50 % away from the fitted point."""
    others = ["rack_bow", "yoke_friction"]
    exact = fit_model(problem, others + ["pinion_runout"])
    tangent = problem.terms["pinion_runout"].linearized(np.array(start))
    screened = fit_model(problem, [problem.terms[n] for n in others] + [tangent])
    assert screened.chi2 == pytest.approx(exact.chi2, rel=1e-7)
    assert screened.chi2 < fit_model(problem, others).chi2 - 100      # the runout is in the residual


def test_a_tangent_far_from_where_the_term_fits_is_told_by_its_linearization_error(problem):
    """selection.linearization_error: the χ² at a tangent fit's parameters with the runout evaluated
    exactly. Near the fit it equals the tangent's; with the phase 90° off, the tangent's solution reads
    e·cos 90° and the exact χ² there is far above the tangent's, so the selection refits it exactly."""
    from rackqc.pipeline.diagnose.selection import TANGENT_TOLERANCE, linearization_error

    others = [problem.terms[n] for n in ("rack_bow", "yoke_friction")]
    runout = problem.terms["pinion_runout"]
    near = fit_model(problem, others + [runout.linearized(np.array([6.1, 41.0]))])
    far = fit_model(problem, others + [runout.linearized(np.array([6.0, 130.0]))])
    assert abs(linearization_error(problem, near, "pinion_runout")) < TANGENT_TOLERANCE
    assert linearization_error(problem, far, "pinion_runout") > 100 * TANGENT_TOLERANCE
