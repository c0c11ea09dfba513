"""Rack flank deviations worked by hand, and on the example CALYPSO report."""

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.product import read_product
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.ingest.calypso import read_calypso
from rackqc.pipeline.quality.deviations import (
    active_flank_length_mm,
    cumulative_pitch_deviation_um,
    profile_evaluation_length_mm,
    rack_deviations,
    single_pitch_deviation_um,
)
from rackqc.pipeline.quality.iso1328 import as_class, rack_grades

DATA = Path(__file__).parents[1] / "data"
PRODUCT = read_product(DATA / "products" / "RP7-M20.toml")
PERFECT = RackGeometry.perfect(PRODUCT)

#: L_α of RP7-M20: working depth 1.0·2 + 2.5 − 0.25·2 = 4.0 mm, along the flank 4.0 / cos 20° = 4.256711 mm.
L_ALPHA_MM = 4.0 / 0.9396926


def _pitch(*values):
    """Per-space pitch array with space 01's 0 in front."""
    return np.array([0.0, *values])


def test_fp_and_Fp_of_a_known_pitch_sequence():
    # pitch 02..05 = 3, −5, 2, 4 µm -> running sum 0, 3, −2, 0, 4 -> Fp = 4 − (−2) = 6; fp = |−5| = 5
    pitch = _pitch(3, -5, 2, 4)
    assert single_pitch_deviation_um(pitch) == 5.0
    assert cumulative_pitch_deviation_um(pitch) == 6.0


def test_Fp_counts_the_zero_before_space_02():
    # 2, 2, 2 -> running sum 0, 2, 4, 6: Fp = 6 (without the leading 0 it would be 6 − 2 = 4)
    assert cumulative_pitch_deviation_um(_pitch(2, 2, 2)) == 6.0


def test_Fp_ignores_the_value_stored_for_space_01():
    pitch = _pitch(3, -5, 2, 4)
    pitch[0] = 99.0   # space 01 has no predecessor: whatever stands there is not a pitch
    assert cumulative_pitch_deviation_um(pitch) == 6.0


def test_helix_slope_of_a_single_helix_error():
    # HELIX_L_03 = 26.01° against 26°: 22 mm · tan(0.01°) = 22 · 1.745329e-4 mm = 3.839724 µm
    helix_l = PERFECT.helix_l_deg.copy()
    helix_l[2] = 26.01
    dev = rack_deviations(PRODUCT, PERFECT.with_changes(helix_l_deg=helix_l))
    assert dev.helix_slope_l_um == pytest.approx(3.839724, abs=1e-6)
    assert dev.helix_slope_r_um == 0.0
    assert dev.helix_slope_l_per_space_um[2] == pytest.approx(3.839724, abs=1e-6)
    assert np.count_nonzero(dev.helix_slope_l_per_space_um) == 1
    assert dev.helix_slope_um == pytest.approx(3.839724, abs=1e-6)


def test_helix_slope_keeps_sign_per_space_and_magnitude_per_rack():
    helix_r = PERFECT.helix_r_deg.copy()
    helix_r[4] = 25.99   # −0.01°: −3.839724 µm in space 05
    dev = rack_deviations(PRODUCT, PERFECT.with_changes(helix_r_deg=helix_r))
    assert dev.helix_slope_r_per_space_um[4] == pytest.approx(-3.839724, abs=1e-6)
    assert dev.helix_slope_r_um == pytest.approx(3.839724, abs=1e-6)


def test_profile_evaluation_length_is_the_active_flank():
    assert active_flank_length_mm(2.5, 2.0, 20.0) == pytest.approx(L_ALPHA_MM)
    assert profile_evaluation_length_mm(PRODUCT) == pytest.approx(4.256711, abs=1e-6)


def test_profile_slope_of_a_single_pressure_angle_error():
    # PRESS_R_05 = 20.05°: 4.256711 mm · tan(0.05°) = 4.256711 · 8.726648e-4 mm = 3.714684 µm
    press_r = PERFECT.press_r_deg.copy()
    press_r[4] = 20.05
    dev = rack_deviations(PRODUCT, PERFECT.with_changes(press_r_deg=press_r))
    assert dev.profile_slope_r_um == pytest.approx(L_ALPHA_MM * math.tan(math.radians(0.05)) * 1000)
    assert dev.profile_slope_r_um == pytest.approx(3.714684, abs=1e-5)
    assert dev.profile_slope_l_um == 0.0


def test_profile_evaluation_length_from_the_product_file(product_with):
    # [quality] profile_evaluation_length_mm = 3.0: 3.0 · 8.726648e-4 mm = 2.617994 µm
    product = product_with("[quality]\nprofile_evaluation_length_mm = 3.0\n")
    press_l = PERFECT.press_l_deg.copy()
    press_l[0] = 20.05
    dev = rack_deviations(product, PERFECT.with_changes(press_l_deg=press_l))
    assert dev.profile_evaluation_length_mm == 3.0
    assert dev.profile_slope_l_um == pytest.approx(2.617994, abs=1e-6)


def test_a_missing_value_makes_the_rack_value_unknown():
    pitch, helix = PERFECT.pitch_um.copy(), PERFECT.helix_l_deg.copy()
    pitch[7], helix[3] = np.nan, np.nan
    dev = rack_deviations(PRODUCT, PERFECT.with_changes(pitch_um=pitch, helix_l_deg=helix))
    assert np.isnan(dev.single_pitch_um) and np.isnan(dev.cumulative_pitch_um)
    assert np.isnan(dev.helix_slope_l_um) and dev.helix_slope_r_um == 0.0
    assert as_class(rack_grades(PRODUCT, dev).overall) is None


def test_many_racks_in_one_call_equal_one_at_a_time():
    rng = np.random.default_rng(3)
    racks = [PERFECT.with_changes(pitch_um=np.r_[0.0, rng.normal(0, 4, 24)],
                                  helix_l_deg=PERFECT.helix_l_deg + rng.normal(0, 0.02, 25),
                                  press_r_deg=PERFECT.press_r_deg + rng.normal(0, 0.1, 25)) for _ in range(5)]
    together = rack_deviations(PRODUCT, racks)
    assert together.cumulative_pitch_um.shape == (5,)
    for i, rack in enumerate(racks):
        alone = rack_deviations(PRODUCT, rack)
        for name in ("single_pitch_um", "cumulative_pitch_um", "helix_slope_l_um", "profile_slope_r_um"):
            assert getattr(together, name)[i] == pytest.approx(getattr(alone, name))


def test_example_calypso_report():
    """RK26-00004: the file's values read here with a few lines, the deviations summed by hand."""
    path = DATA / "cmm" / "RP7-M20_RK26-00004_chr.txt"
    rows = [line.split("\t") for line in path.read_text(encoding="cp1252").splitlines()]
    col = {name: i for i, name in enumerate(rows[0])}
    actual = {row[col["id"]]: float(row[col["actual"]]) for row in rows[1:]}
    pitch = [actual[f"PITCH_{j:02d}"] for j in range(2, 26)]
    running = [0.0, *itertools.accumulate(pitch)]
    helix_l_error = max((actual[f"HELIX_L_{j:02d}"] - 26.0 for j in range(1, 26)), key=abs)

    dev = rack_deviations(PRODUCT, RackGeometry.from_cmm(read_calypso(path).values, PRODUCT))

    # fp: the largest single pitch deviation is PITCH_25 = 7.120320 µm.
    assert dev.single_pitch_um == pytest.approx(max(map(abs, pitch))) == pytest.approx(7.1203197)
    # Fp: the running sum falls to −10.045310 µm after space 14 and climbs to +17.719967 µm at space 25.
    assert dev.cumulative_pitch_um == pytest.approx(max(running) - min(running))
    assert dev.cumulative_pitch_um == pytest.approx(17.7199673 + 10.0453104)
    # fHβ L: HELIX_L_01 = 26.0317772°: 22 mm · tan(0.0317772°) = 12.201570 µm.
    assert helix_l_error == pytest.approx(0.0317772)
    assert dev.helix_slope_l_um == pytest.approx(22000 * math.tan(math.radians(helix_l_error)))
    assert dev.helix_slope_l_um == pytest.approx(12.201570, abs=1e-5)
    # Classes: fp 7.12 <= 8.0 (class 6); Fp 27.8 <= 31 (class 7); fHβ 12.2 > 12 (class 7) -> class 8,
    # the worst, and within the drawing's iso1328_grade_max = 8.
    grades = rack_grades(PRODUCT, dev)
    assert (grades.single_pitch, grades.cumulative_pitch, grades.helix_slope) == (6, 7, 8)
    assert grades.overall == 8
