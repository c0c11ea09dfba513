"""The domain functions return what the dashboard plots, and find what is put there."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics, mesh_phase, tooth_pattern
from rackqc.domain.product import read_product
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.diagnose import (
    order_spectrum,
    per_space,
    stroke_difference,
    synchronous_average,
    time_spectrum,
    time_trend,
)

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture(scope="module")
def product():
    return read_product(DATA / "products" / "RP7-M20.toml")


@pytest.fixture(scope="module")
def kin(product):
    return Kinematics.rack_drive(product, pinion_zero_deg=37.0)


def test_synchronous_average_recovers_a_per_tooth_pattern(product, kin):
    values = np.array([1.0, -2.0, 0.5, 3.0, -1.0, 0.0, -1.5])
    signal = tooth_pattern(kin.pinion_angle_deg, values)
    centres, means, counts = synchronous_average(signal, kin.pinion_angle_deg, n_bins=7 * 8)
    assert counts.sum() == len(signal) and np.all(counts > 0)
    assert np.allclose(means, tooth_pattern(centres, values), atol=0.15)


def test_order_spectra_find_pinion_and_rack_pitch_orders(product, kin):
    theta, s = kin.pinion_angle_deg, kin.rack_position_mm
    signal = 3.0 * np.cos(np.radians(2 * theta)) + 1.0 * np.sin(2 * np.pi * 2.0 * s / product.transverse_pitch_mm)
    per_rev = order_spectrum(signal, theta, kin.direction, 360.0)
    order, amplitude = per_rev.peak(lowest=0.5)
    assert order == pytest.approx(2.0, abs=0.35) and amplitude == pytest.approx(3.0, rel=0.2)
    per_pitch = order_spectrum(signal, s, kin.direction, product.transverse_pitch_mm)
    assert per_pitch.peak(lowest=1.0)[0] == pytest.approx(2.0, abs=0.05)


def test_time_spectrum_in_hz(kin):
    signal = np.sin(2 * np.pi * 3.0 * kin.time_s)
    f, amplitude = time_spectrum(signal, kin.time_s, kin.direction).peak(lowest=0.2)
    assert f == pytest.approx(3.0, abs=0.05) and amplitude == pytest.approx(1.0, rel=0.1)


def test_stroke_difference_and_time_trend(kin):
    friction = 2.0 * kin.direction
    grid, up, down, diff = stroke_difference(friction, kin.rack_position_mm, kin.direction)
    assert np.allclose(diff, 4.0) and np.allclose(up, 2.0) and np.allclose(down, -2.0)
    drift = 0.1 * kin.time_s + 5.0
    trend = time_trend(drift, kin.time_s)
    assert trend.slope == pytest.approx(0.1) and np.allclose(trend.bin_means, 0.1 * trend.bin_centres + 5.0,
                                                              atol=0.1)


def test_per_space_means_follow_the_models_interpolation(product, kin):
    rack = RackGeometry.perfect(product)
    per = np.arange(rack.n_spaces, dtype=float)
    signal = np.interp(kin.rack_position_mm, rack.position_mm, per)
    numbers, means, weight = per_space(signal, kin.rack_position_mm, rack.position_mm)
    reached = weight > 0.5 * weight.max()
    assert list(numbers) == list(range(1, rack.n_spaces + 1))
    assert np.allclose(means[reached], per[reached], atol=0.05)
    assert np.isnan(means[0]) and np.isnan(means[-1])          # the stroke does not reach the end spaces


def test_mesh_phase_is_where_pinion_teeth_meet_tooth_spaces(product):
    rack = RackGeometry.perfect(product)
    pitch = product.transverse_pitch_mm
    for shift in (0.0, 0.1, 0.3, 0.5):
        # tooth 1 in mesh (θ = 0) when the rack stands `shift` pitches past a space centre
        s = np.linspace(-70, 70, 2001)
        theta = (s - rack.position_mm[0] - shift * pitch) * 360.0 / product.travel_per_rev_mm
        assert mesh_phase(theta, s, rack.position_mm, product.pinion.teeth) == pytest.approx(shift, abs=1e-6)
