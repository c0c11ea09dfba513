"""Centre-distance variation per tooth space, seed eq. 16, against values worked by hand."""

import math
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.product import read_product
from rackqc.physics.centre_distance import centre_distance_terms
from rackqc.physics.geometry import RackGeometry

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
TWO_TAN_20 = 2 * math.tan(math.radians(20.0))              # 0.7279405


def _terms(rack):
    d = PRODUCT.rack
    return centre_distance_terms(rack.pitch_um, rack.helix_l_deg, rack.helix_r_deg, rack.overball_dev_mm,
                                 d.helix_angle_deg, d.face_width_mm, d.normal_pressure_angle_deg)


def _only_at(values, index, expected):
    assert values[index] == pytest.approx(expected, rel=1e-12)
    assert np.array_equal(np.delete(values, index), np.zeros(len(values) - 1))


def test_perfect_rack_has_no_centre_distance_variation():
    terms = _terms(RackGeometry.perfect(PRODUCT))
    for values in (terms.pitch_um, terms.lead_um, terms.overball_um, terms.total_um):
        assert np.array_equal(values, np.zeros(25))


def test_one_helix_error_gives_a_lead_term_only_at_its_space():
    rack = RackGeometry.perfect(PRODUCT)
    helix_r = rack.helix_r_deg.copy()
    helix_r[6] = 26.02                                     # HELIX_R_07
    terms = _terms(rack.with_changes(helix_r_deg=helix_r))
    # Δβ = (26 + 26.02)/2 - 26 = 0.01° = 1.745329e-4 rad
    # k |tan Δβ| / (2 tan α_n) = 22 mm * 1.745329e-4 / 0.7279405 = 5.274778e-3 mm = 5.274778 µm
    expected = 22.0 * math.tan(math.radians(0.01)) / TWO_TAN_20 * 1000
    assert expected == pytest.approx(5.274778, abs=1e-6)
    _only_at(terms.lead_um, 6, expected)
    _only_at(terms.total_um, 6, expected)
    assert not terms.pitch_um.any() and not terms.overball_um.any()


def test_lead_term_is_a_magnitude_of_the_mean_helix_deviation():
    # Either sign of misfit tightens the space; opposite flank errors leave
    # the mean helix nominal (they roll the rack instead).
    plus = centre_distance_terms(0.0, 26.0, 26.02, 0.0, 26.0, 22.0, 20.0).lead_um
    minus = centre_distance_terms(0.0, 26.0, 25.98, 0.0, 26.0, 22.0, 20.0).lead_um
    assert minus == pytest.approx(plus, rel=1e-9)
    assert centre_distance_terms(0.0, 25.98, 26.02, 0.0, 26.0, 22.0, 20.0).lead_um == pytest.approx(0, abs=1e-9)


def test_one_pitch_error_gives_a_pitch_term_only_at_its_space():
    rack = RackGeometry.perfect(PRODUCT)
    pitch = rack.pitch_um.copy()
    pitch[9] = 8.0                                         # PITCH_10 = +8 µm
    terms = _terms(rack.with_changes(pitch_um=pitch))
    # |Δp| / (2 tan α_n) = 8 µm / 0.7279405 = 10.98991 µm
    _only_at(terms.pitch_um, 9, 8.0 / TWO_TAN_20)
    assert 8.0 / TWO_TAN_20 == pytest.approx(10.98991, abs=1e-5)
    pitch[9] = -8.0                                        # a short pitch tightens the same
    _only_at(_terms(rack.with_changes(pitch_um=pitch)).pitch_um, 9, 8.0 / TWO_TAN_20)


def test_one_overball_error_shifts_the_pitch_line():
    rack = RackGeometry.perfect(PRODUCT)
    overball = rack.overball_dev_mm.copy()
    overball[3] = 0.005                                    # OVERBALL_04 5 µm over nominal
    _only_at(_terms(rack.with_changes(overball_dev_mm=overball)).overball_um, 3, 5.0)
    overball[3] = -0.005                                   # signed: under nominal moves it in
    _only_at(_terms(rack.with_changes(overball_dev_mm=overball)).overball_um, 3, -5.0)


def test_total_is_the_sum_and_broadcasts_over_gear_sets():
    rng = np.random.default_rng(3)
    pitch = rng.normal(0, 4, (5, 25))
    beta_l, beta_r = 26 + rng.normal(0, 0.02, (2, 5, 25))
    overball = rng.normal(0, 0.004, (5, 25))
    terms = centre_distance_terms(pitch, beta_l, beta_r, overball, 26.0, 22.0, 20.0)
    assert terms.total_um.shape == (5, 25)
    assert np.allclose(terms.total_um, terms.pitch_um + terms.lead_um + terms.overball_um)
    one = centre_distance_terms(pitch[4, 2], beta_l[4, 2], beta_r[4, 2], overball[4, 2], 26.0, 22.0, 20.0)
    assert one.total_um == pytest.approx(terms.total_um[4, 2], rel=1e-12)
