"""ISO 1328-1:2013 tolerances, rounding and grading, worked by hand for RP7-M20.

Geometry: the mating pinion's reference diameter d = z m_n / cos β
= 7 · 2 / cos 26° = 14 / 0.8987940 = 15.576427 mm; √d = 3.946698;
m_n = 2 mm; face width b = 22 mm, √b = 4.690416.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.product import read_product
from rackqc.pipeline.quality.deviations import RackDeviations
from rackqc.pipeline.quality.iso1328 import (
    WORSE_THAN_11,
    as_class,
    class_factor,
    class_from_table,
    cumulative_pitch_tolerance_um,
    grade,
    helix_slope_tolerance_um,
    pinion_reference_diameter_mm,
    profile_slope_tolerance_um,
    rack_grades,
    rack_tolerance_tables_um,
    round_tolerance_um,
    single_pitch_tolerance_um,
)

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
D = 15.576427
PITCH_GEOMETRY = {"reference_diameter_mm": D, "normal_module_mm": 2.0}


@pytest.mark.parametrize("raw, rounded", [
    (4.94, 4.9), (4.96, 5.0), (4.45, 4.5),    # below 5 µm: nearest 0.1 (half up)
    (5.0, 5.0), (7.2, 7.0), (7.25, 7.5), (7.3, 7.5), (9.74, 9.5), (9.76, 10.0),  # 5..10: nearest 0.5
    (10.0, 10.0),                              # 10 itself is in the 0.5 band: stays 10
    (10.4, 10.0), (10.5, 11.0), (12.6, 13.0), (46.52, 47.0),  # above 10: nearest integer
])
def test_rounding_rule_at_band_boundaries(raw, rounded):
    assert round_tolerance_um(raw) == rounded


def test_rounding_is_vectorised():
    np.testing.assert_array_equal(round_tolerance_um([4.96, 7.3, 10.4, 12.6]), [5.0, 7.5, 10.0, 13.0])


def test_reference_diameter_is_the_mating_pinions():
    assert pinion_reference_diameter_mm(PRODUCT) == pytest.approx(14 / math.cos(math.radians(26)))
    assert pinion_reference_diameter_mm(PRODUCT) == pytest.approx(D, abs=1e-6)


def test_class_5_tolerances_by_hand():
    # f_pT  = 0.001·15.576 + 0.4·2 + 5                 = 0.015576 + 0.8 + 5          = 5.815576 -> 6.0
    # F_pT  = 0.002·15.576 + 0.55·3.946698 + 0.7·2 + 12 = 0.031153 + 2.170684 + 13.4 = 15.601837 -> 16
    # f_HαT = 0.4·2 + 0.001·15.576 + 4                 = 4.815576 -> 4.8 (below 5: 0.1 steps)
    # f_HβT = 0.05·3.946698 + 0.35·4.690416 + 4        = 0.197335 + 1.641646 + 4  = 5.838980 -> 6.0
    assert single_pitch_tolerance_um(5, D, 2.0, rounded=False) == pytest.approx(5.815576, abs=1e-6)
    assert cumulative_pitch_tolerance_um(5, D, 2.0, rounded=False) == pytest.approx(15.601837, abs=1e-6)
    assert profile_slope_tolerance_um(5, D, 2.0, rounded=False) == pytest.approx(4.815576, abs=1e-6)
    assert helix_slope_tolerance_um(5, D, 22.0, rounded=False) == pytest.approx(5.838980, abs=1e-6)
    assert single_pitch_tolerance_um(5, D, 2.0) == 6.0
    assert cumulative_pitch_tolerance_um(5, D, 2.0) == 16.0
    assert profile_slope_tolerance_um(5, D, 2.0) == 4.8
    assert helix_slope_tolerance_um(5, D, 22.0) == 6.0


def test_profile_slope_tolerance_carries_the_diameter_term():
    # (7): f_HαT = 0.4 m_n + 0.001 d + 4; at d = 1000 mm: 0.8 + 1.0 + 4 = 5.8 -> 6.0
    # (without the 0.001 d term, as one source reads it, it would be 4.8)
    assert profile_slope_tolerance_um(5, 1000.0, 2.0) == 6.0


def test_step_of_root_two_from_the_unrounded_class_5_value():
    # f_pT class A = 5.815576 · √2^(A−5):
    #   A=1: /4 = 1.453894 -> 1.5;  A=4: /√2 = 4.112232 -> 4.1;  A=6: ·√2 = 8.224464 -> 8.0
    #   A=7: ·2 = 11.631152 -> 12;  A=11: ·8 = 46.524608 -> 47
    got = single_pitch_tolerance_um(np.array([1, 4, 6, 7, 11]), D, 2.0)
    np.testing.assert_array_equal(got, [1.5, 4.1, 8.0, 12.0, 47.0])
    # Rounded class 6 is not √2 · rounded class 5 (6.0 · 1.414 = 8.49 -> 8.5): the factor acts before rounding.
    assert class_factor(7) == pytest.approx(2.0)


def test_class_outside_1_to_11_is_refused():
    for bad in (0, 12, 5.5):
        with pytest.raises(ValueError, match="1..11"):
            class_factor(bad)


@pytest.mark.parametrize("deviation, expected", [
    (0.0, 1),
    (1.5, 1), (1.51, 2),      # class 1 tolerance 1.5
    (4.1, 4), (4.11, 5),      # class 4 is 4.1 rounded (4.112 raw): rounding decides
    (6.0, 5), (6.01, 6),      # class 5: 6.0
    (-6.0, 5),                # a signed deviation is graded by its magnitude
    (47.0, 11), (47.01, WORSE_THAN_11),   # beyond class 11 (47): 12 means ">11"
])
def test_grade_at_class_boundaries(deviation, expected):
    assert grade(deviation, single_pitch_tolerance_um, **PITCH_GEOMETRY) == expected


def test_grade_of_missing_deviation_is_none():
    assert grade(float("nan"), single_pitch_tolerance_um, **PITCH_GEOMETRY) is None


def test_class_from_table_is_vectorised_and_keeps_unknown():
    table = single_pitch_tolerance_um(np.arange(1, 12), D, 2.0)
    got = class_from_table([0.0, 6.0, 6.01, np.nan, 100.0], table)
    np.testing.assert_array_equal(got, [1, 5, 6, np.nan, WORSE_THAN_11])
    assert as_class(got[3]) is None and as_class(got[2]) == 6


def _deviations(fp, Fp, fHa, fHb) -> RackDeviations:
    """Rack values only (the L flank carries fHα and fHβ, the R flank is perfect)."""
    return RackDeviations(single_pitch_um=fp, cumulative_pitch_um=Fp, helix_slope_l_um=fHb, helix_slope_r_um=0.0,
                          profile_slope_l_um=fHa, profile_slope_r_um=0.0, helix_slope_l_per_space_um=None,
                          helix_slope_r_per_space_um=None, profile_slope_l_per_space_um=None,
                          profile_slope_r_per_space_um=None, helix_evaluation_length_mm=22.0,
                          profile_evaluation_length_mm=4.26)


def test_rack_grades_take_the_worst_characteristic():
    # fp 6.0 -> 5; Fp 16 -> 5; fHα 4.8 -> 5; fHβ 8.5 -> 6 (class 6: 5.838980·√2 = 8.257 -> 8.5)
    dev = _deviations(fp=6.0, Fp=16.0, fHa=4.8, fHb=8.5)
    g = rack_grades(PRODUCT, dev)
    assert (g.single_pitch, g.cumulative_pitch, g.profile_slope, g.helix_slope) == (5, 5, 5, 6)
    assert g.overall == 6


def test_one_unknown_characteristic_makes_the_overall_class_unknown():
    dev = _deviations(fp=6.0, Fp=np.nan, fHa=0.0, fHb=0.0)
    assert as_class(rack_grades(PRODUCT, dev).overall) is None


def test_override_table_replaces_the_formula(product_with):
    table = "[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]"
    product = product_with(f"[quality.tolerances_um]\nsingle_pitch = {table}\n")
    np.testing.assert_array_equal(rack_tolerance_tables_um(product)["single_pitch"], np.arange(1, 12))
    # fp = 6.0 µm: class 6 in the plant's table (the ISO formula gives class 5); the others stay ISO.
    dev = _deviations(fp=6.0, Fp=16.0, fHa=0.0, fHb=0.0)
    g = rack_grades(product, dev)
    assert g.single_pitch == 6 and g.cumulative_pitch == 5


def test_reference_diameter_override(product_with):
    # F_pT class 5 at d = 100: 0.2 + 0.55·10 + 1.4 + 12 = 19.1 -> 19 (16 with the pinion's d)
    product = product_with("[quality]\nreference_diameter_mm = 100.0\n")
    assert rack_tolerance_tables_um(product)["cumulative_pitch"][4] == 19.0


@pytest.mark.parametrize("section, message", [
    ("[quality.tolerances_um]\nsingle_pitch = [1, 2, 3]\n", "needs 11 values"),
    ("[quality.tolerances_um]\nsingle_pitch = [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 10]\n", "must not decrease"),
    ("[quality.tolerances_um]\nfp = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]\n", "unknown characteristic"),
    ("[quality]\nreference_diameter = 15.0\n", "reference_diameter"),
])
def test_bad_override_names_its_key(product_with, section, message):
    product = product_with(section)
    with pytest.raises(ValueError, match=message) as err:
        rack_tolerance_tables_um(product)
    assert "quality" in str(err.value)


def test_formula_outside_scope_needs_a_table(product_with):
    # ISO 1328-1:2013 holds for z >= 5 and is not to be extrapolated: a 4-tooth pinion needs the plant's tables.
    four_teeth = ("teeth = 7", "teeth = 4")
    with pytest.raises(ValueError, match="teeth = 4 is outside"):
        rack_tolerance_tables_um(product_with(replace=four_teeth))
    rows = "\n".join(f"{n} = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]"
                     for n in ("single_pitch", "cumulative_pitch", "profile_slope", "helix_slope"))
    tables = rack_tolerance_tables_um(product_with(f"[quality.tolerances_um]\n{rows}\n", replace=four_teeth))
    assert set(tables) == {"single_pitch", "cumulative_pitch", "profile_slope", "helix_slope"}
