"""Noise floor, GLS whitening, fitting and selection on synthetic residuals with known answers."""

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
from rackqc.pipeline.diagnose.fit import fit_model
from rackqc.pipeline.diagnose.gls import Whitener
from rackqc.pipeline.diagnose.noise import NoiseModel, estimate_noise, sensor_noise, space_basis, structure_blocks
from rackqc.pipeline.diagnose.problem import build_problem, prepare_term
from rackqc.pipeline.diagnose.residuals import residuals
from rackqc.pipeline.diagnose.rundata import RunData
from rackqc.pipeline.diagnose.selection import forward_select

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture(scope="module")
def product():
    return read_product(DATA / "products" / "RP7-M20.toml")


@pytest.fixture(scope="module")
def setup(product):
    kin = Kinematics.rack_drive(product, pinion_zero_deg=123.0)
    rack = RackGeometry.perfect(product)
    ctx = EffectContext(kin, product, rack, AnalyticalModel(product).predict(rack, kin).channels())
    return kin, rack, ctx


def synthetic(product, setup, effects: dict, rng, sigma_w=0.4, sigma_s=1.0, offset=3.0):
    """A yoke residual: the effects' contributions + an offset + per-space errors + white noise."""
    kin, rack, ctx = setup
    B = space_basis(rack.position_mm, kin.rack_position_mm)
    y = offset + B @ rng.normal(0, sigma_s, B.shape[1]) + rng.normal(0, sigma_w, len(kin.time_s))
    for name, params in effects.items():
        y += for_product(BUILTIN_EFFECTS[name], product).contribution(ctx, params).get("yoke_position", 0.0)
    return y


def test_sensor_noise_from_second_differences_ignores_smooth_structure_and_quantisation():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 60, 6000)
    smooth = 20 * np.sin(2 * np.pi * t / 30) + 3 * np.sign(np.sin(2 * np.pi * t / 60))
    assert sensor_noise(smooth + rng.normal(0, 0.4, t.size)) == pytest.approx(0.4, rel=0.05)
    quantised = np.round((smooth / 1e4 + rng.normal(0, 6e-4, t.size)) / 2e-4) * 2e-4
    assert sensor_noise(quantised) == pytest.approx(np.sqrt(6e-4 ** 2 + 2e-4 ** 2 / 12), rel=0.05)


def test_reml_finds_the_per_space_scatter(product, setup):
    kin, rack, _ = setup
    B = space_basis(rack.position_mm, kin.rack_position_mm)
    blocks = structure_blocks(kin.rack_position_mm, kin.pinion_angle_deg, product.pinion.teeth)
    X = np.column_stack([np.ones(len(B))] + list(blocks.values()))
    rng = np.random.default_rng(1)
    found = [estimate_noise(synthetic(product, setup, {}, rng), B, X).sigma_space for _ in range(40)]
    assert np.mean(found) == pytest.approx(1.0, rel=0.1)
    none = estimate_noise(np.random.default_rng(2).normal(0, 0.4, len(B)), B, X)
    assert none.sigma_space < 0.1 and none.floor == pytest.approx(0.4, rel=0.05)


def test_whitened_norm_is_the_gls_chi2_with_the_offset_profiled(product, setup):
    kin, rack, _ = setup
    rows = np.arange(0, len(kin.time_s), 20)                       # small enough for a dense Σ
    B = space_basis(rack.position_mm, kin.rack_position_mm)[rows]
    B = B[:, B.sum(axis=0) > 0]
    noise = NoiseModel(0.4, 1.3, B)
    u = np.random.default_rng(3).normal(size=len(rows)) + 7.0
    sigma = 0.4 ** 2 * np.eye(len(rows)) + 1.3 ** 2 * B @ B.T
    inv = np.linalg.inv(sigma)
    one = np.ones(len(rows))
    offset = (one @ inv @ u) / (one @ inv @ one)
    chi2 = (u - offset) @ inv @ (u - offset)
    w = Whitener.of(noise)
    assert w.whiten(u) @ w.whiten(u) == pytest.approx(chi2, rel=1e-9)
    assert w.offset(u) == pytest.approx(offset, rel=1e-9)


def test_linear_effects_are_recognised_and_nonlinear_ones_not(product, setup):
    *_, ctx = setup
    kinds = {name: prepare_term(for_product(cls, product), ctx, cls.channels).linear
             for name, cls in BUILTIN_EFFECTS.items()}
    assert kinds == {"pinion_runout": False, "pinion_pitch": True, "pinion_helix": True,
                     "yoke_friction": True, "thermal_drift": True, "rack_bow": True}


def problem_for(product, setup, y, names):
    kin, rack, ctx = setup
    n = len(y)
    run = RunData("GS", "rack_drive", kin, {"yoke_position": y})
    predicted = {"yoke_position": np.zeros(n)}
    effects = [for_product(BUILTIN_EFFECTS[n_], product) for n_ in names]
    return build_problem({"yoke_position": residuals(run, predicted)["yoke_position"]}, ctx, effects)


def test_bounded_solve_is_the_bounded_least_squares_whatever_the_scales():
    # Channels' whitened columns differ by 10¹⁰ in curvature; the rank and the bounded solve must not care.
    from types import SimpleNamespace

    from scipy.optimize import lsq_linear

    from rackqc.pipeline.diagnose.fit import _solve
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 4)) * np.array([1e5, 1.0, 1.0, 0.01])
    y = X @ np.array([1e-5, 3.0, -2.0, 50.0]) + rng.normal(size=200)
    bounds = SimpleNamespace(guess=np.zeros(4), lower=np.array([-1, -1, -10, -100.0]),
                             upper=np.array([1, 1, 10, 100.0]))
    assert np.allclose(_solve(X.T @ X, X.T @ y, bounds), lsq_linear(X, y, bounds=(bounds.lower, bounds.upper)).x,
                       rtol=1e-6)
    bounds.lower, bounds.upper = np.full(4, -np.inf), np.full(4, np.inf)
    assert np.allclose(_solve(X.T @ X, X.T @ y, bounds), np.linalg.lstsq(X, y, rcond=None)[0], rtol=1e-8)


def test_runout_phase_is_found_from_any_start_and_a_pattern_keeps_zero_mean(product, setup):
    rng = np.random.default_rng(4)
    pattern = np.array([2.0, -1.0, 0.5, 1.5, -2.5, 0.0, -0.5])
    truth = {"pinion_runout": {"e": 12.0, "psi": 170.0},
             "pinion_pitch": {f"fp_{k + 1:02d}": v for k, v in enumerate(pattern)}}
    y = synthetic(product, setup, truth, rng)
    problem = problem_for(product, setup, y, ["pinion_runout", "pinion_pitch"])
    fit = fit_model(problem, ["pinion_runout", "pinion_pitch"])
    runout = fit.fits["pinion_runout"].params
    assert runout["e"] == pytest.approx(12.0, rel=0.05)
    assert abs((runout["psi"] - 170.0 + 180) % 360 - 180) < 3.0
    fitted = np.array(list(fit.fits["pinion_pitch"].params.values()))
    assert fitted.mean() == pytest.approx(0.0, abs=1e-6)      # the unobservable mean stays at the guesses'
    assert np.allclose(fitted, pattern, atol=0.4)


def test_selection_adds_only_what_is_there_and_pins_are_implausible(product, setup):
    rng = np.random.default_rng(5)
    y = synthetic(product, setup, {"rack_bow": {"bow": 12.0, "s_bow": 0.0}}, rng)
    problem = problem_for(product, setup, y, list(BUILTIN_EFFECTS))
    selection = forward_select(problem)
    assert selection.selected == ("rack_bow",)
    bow = selection.candidates[0]
    assert bow.selected and bow.plausible and bow.criterion < -10 and bow.explained_fraction > 0.9
    assert all(not c.selected for c in selection.candidates[1:])
    # A bow far beyond its bounds pins the fit at the bound: implausible, not selected.
    y_big = synthetic(product, setup, {"rack_bow": {"bow": 0.0, "s_bow": 0.0}}, rng) + \
        200.0 * (1 - (2 * setup[0].rack_position_mm / ((product.rack.tooth_spaces - 1) * product.transverse_pitch_mm)) ** 2)
    big = forward_select(problem_for(product, setup, y_big, ["rack_bow"]))
    assert big.selected == () and not big.candidates[0].plausible
    assert "bound" in big.candidates[0].problems[0]
