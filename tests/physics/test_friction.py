"""Yoke load, rack force and pinion torque, against values worked by hand."""

import math
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.product import read_product
from rackqc.physics.friction import pinion_torque_Nm, rack_force_N, yoke_force_N

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
# 35 N + 0.06 * 900 N + 0.08 * 900 N / cos 20° = 35 + 54 + 72 / 0.9396926 = 35 + 54 + 76.62080 = 165.62080 N
PERFECT_FORCE = 35 + 0.06 * 900 + 0.08 * 900 / math.cos(math.radians(20))


def test_yoke_force_is_preload_at_the_tightest_point_plus_the_spring():
    # ΔCD 3, 7, 13 µm: min 3 µm; 900 N + 250 N/mm * (0, 4, 10) µm = 900, 901, 902.5 N
    assert np.allclose(yoke_force_N([3.0, 7.0, 13.0], 900.0, 250.0), [900.0, 901.0, 902.5])
    # NaN samples (outside the measured spaces) do not take part in the minimum
    assert np.allclose(yoke_force_N([np.nan, 0.0, 4.0], 900.0, 250.0), [np.nan, 900.0, 901.0], equal_nan=True)


def test_yoke_force_minimum_is_per_gear_set():
    cdv = np.array([[0.0, 8.0], [20.0, 24.0]])
    assert np.allclose(yoke_force_N(cdv, 900.0, 250.0), [[900.0, 902.0], [900.0, 901.0]])


def test_rack_force_of_a_perfect_rack_follows_the_direction():
    fr = PRODUCT.friction
    force = rack_force_N(np.array([1, -1, 0]), np.full(3, 900.0), fr.bush_force_N, fr.yoke_mu,
                         fr.mesh_mu, PRODUCT.rack.normal_pressure_angle_deg)
    assert PERFECT_FORCE == pytest.approx(165.62080, abs=1e-5)
    assert force == pytest.approx([PERFECT_FORCE, -PERFECT_FORCE, 0.0], rel=1e-12)


def test_pinion_torque_is_force_times_effective_radius():
    # travel per rev = 7 * π * 2 mm / cos 26° = 48.93479 mm
    # T = 165.62080 N * 48.93479 mm / (2π) / 1000 = 1.289890 N·m
    travel = 7 * math.pi * 2.0 / math.cos(math.radians(26.0))
    assert PRODUCT.travel_per_rev_mm == pytest.approx(travel)
    expected = PERFECT_FORCE * travel / (2 * math.pi) / 1000
    assert expected == pytest.approx(1.289890, abs=1e-6)
    assert pinion_torque_Nm(PERFECT_FORCE, travel) == pytest.approx(expected, rel=1e-12)
    assert pinion_torque_Nm(np.array([-PERFECT_FORCE]), travel) == pytest.approx([-expected])
