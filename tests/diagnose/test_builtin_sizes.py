"""Issue 13, part 7: the size of every parameter's signal of every built-in effect, against a hand
calculation from the seed's formulas and the design's numbers (m_n 2 mm, α_n 20°, β 26°, 25 tooth
spaces, 7 pinion teeth: rackqc/sample_data/design.py), so that changing a built-in's scale fails here.

The numbers are written out, not computed with the effects' own helpers: that is the point.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.effects.base import EffectContext
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.sample_data.design import DEFAULT_PRODUCT

PRODUCT = DEFAULT_PRODUCT
#: Length of the toothed part between the first and last space centres: 24 × π·2 mm / cos 26° (mm).
LENGTH_MM = 24 * math.pi * 2.0 / math.cos(math.radians(26.0))
#: Seed eq. 12: yoke travel per µm of pitch deviation, 1 / (2 tan 20°).
YOKE_PER_PITCH = 1.0 / (2.0 * math.tan(math.radians(20.0)))          # 1.3737
#: Seed eq. 15: rack roll per deg of helix difference, 1 / (2 tan 20° cos 26°) (sign: −).
ROLL_PER_HELIX = 1.0 / (2.0 * math.tan(math.radians(20.0)) * math.cos(math.radians(26.0)))   # 1.5284


def signal(name: str, params: dict, s_mm=(0.0,), theta_deg=(0.0,), direction=(1,), t_s=(0.0,)) -> dict:
    n = max(len(s_mm), len(theta_deg), len(direction), len(t_s))
    grow = lambda a, kind: np.resize(np.asarray(a, kind), n)          # noqa: E731
    kin = Kinematics(grow(t_s, float), grow(s_mm, float), grow(direction, int), grow(theta_deg, float))
    effect = for_product(BUILTIN_EFFECTS[name], PRODUCT)
    full = {p.name: 0.0 for p in effect.parameters} | params
    return effect.contribution(EffectContext(kin, PRODUCT, None, {}), full)


def test_the_design_is_the_one_the_hand_numbers_are_for():
    assert (PRODUCT.rack.normal_module_mm, PRODUCT.rack.normal_pressure_angle_deg, PRODUCT.rack.helix_angle_deg,
            PRODUCT.rack.tooth_spaces, PRODUCT.pinion.teeth) == (2.0, 20.0, 26.0, 25, 7)


def test_rack_bow_its_height_at_the_centre_and_the_s_terms_peak():
    centre, peak, end = 0.0, LENGTH_MM / (2 * math.sqrt(3.0)), LENGTH_MM / 2
    bow = signal("rack_bow", {"bow": 10.0}, s_mm=(centre, end, -end))["yoke_position"]
    assert bow == pytest.approx([10.0, 0.0, 0.0], abs=1e-9)             # 10·(1 − x²)
    s_term = signal("rack_bow", {"s_bow": 3.0}, s_mm=(peak, -peak, centre, end))["yoke_position"]
    assert s_term == pytest.approx([3.0, -3.0, 0.0, 0.0], abs=1e-9)     # its peak is s_bow, at x = ±1/√3
    dense = signal("rack_bow", {"s_bow": 3.0}, s_mm=np.linspace(-end, end, 2001))["yoke_position"]
    assert np.max(np.abs(dense)) == pytest.approx(3.0, rel=1e-4)


def test_pinion_runout_e_is_the_yoke_amplitude_and_minus_psi_the_high_point():
    y = signal("pinion_runout", {"e": 7.0, "psi": 30.0}, theta_deg=(-30.0, 150.0, 60.0))["yoke_position"]
    assert y == pytest.approx([7.0, -7.0, 0.0], abs=1e-9)


def test_pinion_pitch_one_tooth_moves_the_yoke_by_fp_over_2_tan_alpha():
    theta = np.linspace(0.0, 360.0, 7 * 400, endpoint=False)
    y = signal("pinion_pitch", {"fp_01": 10.0}, theta_deg=theta)["yoke_position"]
    assert np.max(y) == pytest.approx(10.0 * YOKE_PER_PITCH, rel=1e-3) and np.min(y) == pytest.approx(0.0, abs=1e-9)
    assert 10.0 * YOKE_PER_PITCH == pytest.approx(13.737, abs=1e-3)


def test_pinion_helix_one_tooth_rolls_the_rack_by_dbeta_over_2_tan_alpha_cos_beta():
    theta = np.linspace(0.0, 360.0, 7 * 400, endpoint=False)
    roll = signal("pinion_helix", {"dbeta_01": 0.02}, theta_deg=theta)["rack_roll"]
    assert np.max(np.abs(roll)) == pytest.approx(0.02 * ROLL_PER_HELIX, rel=1e-3)
    assert np.min(roll) == pytest.approx(-0.02 * ROLL_PER_HELIX, rel=1e-3)    # seed eq. 15's sign: −
    assert ROLL_PER_HELIX == pytest.approx(1.5284, abs=1e-4)


def test_yoke_friction_lags_by_its_amplitudes_with_the_stroke_direction():
    out = signal("yoke_friction", {"a_yoke": 3.0, "a_roll": 0.002}, direction=(1, -1))
    assert out["yoke_position"] == pytest.approx([3.0, -3.0]) and out["rack_roll"] == pytest.approx([0.002, -0.002])


def test_thermal_drift_rate_is_um_per_second_about_the_runs_middle():
    y = signal("thermal_drift", {"rate": 0.1}, t_s=(0.0, 15.0, 30.0))["yoke_position"]
    assert y == pytest.approx([-1.5, 0.0, 1.5])


def test_every_built_in_and_every_parameter_is_covered_here():
    covered = {"rack_bow": {"bow", "s_bow"}, "pinion_runout": {"e", "psi"}, "yoke_friction": {"a_yoke", "a_roll"},
               "thermal_drift": {"rate"}, "pinion_pitch": {"fp_"}, "pinion_helix": {"dbeta_"}}
    assert set(BUILTIN_EFFECTS) == set(covered)
    for name, cls in BUILTIN_EFFECTS.items():
        names = {p.name for p in for_product(cls, PRODUCT).parameters}
        assert all(any(n == c or (c.endswith("_") and n.startswith(c)) for c in covered[name]) for n in names), name
