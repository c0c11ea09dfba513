"""Roll and yaw per tooth space, seed eq. 12-15, against values worked by hand."""

import math
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.product import read_product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.roll import roll_approx, roll_exact, yaw_deg

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
r = math.radians


def _angles(rack):
    return rack.helix_l_deg, rack.helix_r_deg, rack.press_l_deg, rack.press_r_deg


def test_perfect_rack_has_no_roll():
    rack = RackGeometry.perfect(PRODUCT)
    assert np.array_equal(roll_exact(*_angles(rack)), np.zeros(25))
    assert np.array_equal(roll_approx(*_angles(rack)), np.zeros(25))
    assert np.allclose(yaw_deg(rack.helix_l_deg, rack.helix_r_deg), 26.0)


def test_one_helix_error_rolls_only_its_space():
    rack = RackGeometry.perfect(PRODUCT)
    helix_r = rack.helix_r_deg.copy()
    helix_r[6] = 26.02                                     # HELIX_R_07
    phi = roll_exact(rack.helix_l_deg, helix_r, rack.press_l_deg, rack.press_r_deg)
    # eq. 14: (tan 26° - tan 26.02°) / (tan 20°/cos 26° + tan 20°/cos 26.02°)
    #   = (0.4877326 - 0.4881648) / (0.3639702/0.8987940 + 0.3639702/0.8986410)
    #   = -4.32176e-4 / (0.4049540 + 0.4050230) = -5.33566e-4 rad = -0.0305711°
    expected = math.degrees((math.tan(r(26)) - math.tan(r(26.02)))
                            / (math.tan(r(20)) / math.cos(r(26)) + math.tan(r(20)) / math.cos(r(26.02))))
    assert expected == pytest.approx(-0.0305711, abs=1e-7)
    assert phi[6] == pytest.approx(expected, rel=1e-12)
    assert np.array_equal(np.delete(phi, 6), np.zeros(24))
    # eq. 15 with β = mean helix 26.01°: -(0.02° in rad) / (2 tan 20° cos 26.01°)
    #   = -3.49066e-4 / (0.7279405 * 0.8987175) = -5.33566e-4 rad, the same to 1e-11
    approx = roll_approx(rack.helix_l_deg, helix_r, rack.press_l_deg, rack.press_r_deg)
    assert approx[6] == pytest.approx(
        math.degrees(-r(0.02) / (2 * math.tan(r(20)) * math.cos(r(26.01)))), rel=1e-12)
    assert yaw_deg(26.0, 26.02) == pytest.approx(26.01)


def test_roll_sign_flips_with_the_flank():
    # A steeper L flank instead of R mirrors the space: the roll changes sign.
    assert roll_exact(26.02, 26.0, 20.0, 20.0) == pytest.approx(-roll_exact(26.0, 26.02, 20.0, 20.0))


def test_pressure_angle_alone_does_not_roll():
    # Parallel flanks (equal helix) give tan β_L - tan β_R = 0 whatever α is.
    assert roll_exact(26.0, 26.0, 20.3, 19.8) == 0.0


def _difference(scale, helix_ref_deg=None):
    # A realistic space: R flank steeper, L pressure angle larger, all scaled together.
    angles = (26.0 - 0.01 * scale, 26.0 + 0.02 * scale, 20.0 + 0.05 * scale, 20.0)
    return roll_exact(*angles) - roll_approx(*angles, helix_ref_deg=helix_ref_deg)


def test_exact_and_approximate_roll_agree_to_second_order():
    # About the mean helix the second-order terms of eq. 14 cancel: the
    # difference is third order, halving the errors divides it by 2^3 = 8.
    ratios = [_difference(s) / _difference(s / 2) for s in (4.0, 2.0, 1.0)]
    assert ratios == pytest.approx([8.0] * 3, rel=0.02)
    # About the nominal helix instead, it is second order: 2^2 = 4.
    ratios = [_difference(s, 26.0) / _difference(s / 2, 26.0) for s in (4.0, 2.0, 1.0)]
    assert ratios == pytest.approx([4.0] * 3, rel=0.02)
    # And small at a real error: below 1e-4 of the roll itself.
    assert abs(_difference(1.0)) < 1e-4 * abs(roll_exact(25.99, 26.02, 20.05, 20.0))


def test_broadcasts_over_gear_sets_and_spaces():
    rng = np.random.default_rng(7)
    beta_l, beta_r = 26 + rng.normal(0, 0.02, (2, 3, 25))
    alpha_l, alpha_r = 20 + rng.normal(0, 0.1, (2, 3, 25))
    phi = roll_exact(beta_l, beta_r, alpha_l, alpha_r)
    assert phi.shape == (3, 25)
    assert phi[2, 11] == roll_exact(beta_l[2, 11], beta_r[2, 11], alpha_l[2, 11], alpha_r[2, 11])
    # Scalars (the drawing's pressure angle) broadcast against arrays.
    assert roll_approx(beta_l, beta_r, 20.0, 20.0).shape == (3, 25)
