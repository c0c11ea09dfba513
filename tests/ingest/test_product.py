"""Product design files: the example validates; an absurd or missing value names its key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rackqc.domain.errors import ReadError
from rackqc.domain.product import parse_product, read_product

EXAMPLE = Path(__file__).resolve().parents[1] / "data" / "products" / "RP7-M20.toml"


def test_example_reads_with_derived_kinematics():
    product = read_product(EXAMPLE)
    assert product.id == "RP7-M20"
    assert product.rack.tooth_spaces == 25 and product.pinion.teeth == 7
    assert product.limits.rack_force_N == (150.0, 350.0)
    # pi * 2 mm / cos(26 deg) = 6.9907 mm between spaces, 7 teeth per revolution.
    assert product.transverse_pitch_mm == pytest.approx(math.pi * 2.0 / math.cos(math.radians(26.0)))
    assert product.travel_per_rev_mm == pytest.approx(7 * 6.990684, rel=1e-6)


@pytest.mark.parametrize("old, new, key", [
    ("normal_module_mm = 2.0", "normal_module_mm = -2.0", "rack.normal_module_mm"),
    ("normal_pressure_angle_deg = 20.0", "normal_pressure_angle_deg = 0", "rack.normal_pressure_angle_deg"),
    ("teeth = 7\n", "", "pinion.teeth"),
    ("rack_force_N = [150.0, 350.0]", "rack_force_N = [350.0, 150.0]", "limits"),
    ('preload_N = 900.0', 'preload_N = "heavy"', "yoke.preload_N"),
])
def test_absurd_or_missing_value_names_the_key(old, new, key):
    text = EXAMPLE.read_text().replace(old, new)
    with pytest.raises(ReadError) as err:
        parse_product(text, "RP7-M20.toml")
    assert f"'{key}" in str(err.value) and "RP7-M20.toml" in str(err.value)


def test_broken_toml_names_the_line(tmp_path):
    bad = tmp_path / "RP7-M20.toml"
    bad.write_text(EXAMPLE.read_text().replace("[pinion]", "[pinion"))
    with pytest.raises(ReadError, match=r"RP7-M20.toml: line \d+"):
        read_product(bad)


def test_extra_keys_are_kept_for_later_models():
    product = parse_product(EXAMPLE.read_text() + "\n[bush]\nstiffness_N_per_mm = 4000.0\n")
    assert product.model_dump()["bush"]["stiffness_N_per_mm"] == 4000.0
