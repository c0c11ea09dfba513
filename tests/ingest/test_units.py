"""Unit conversion of bench channels to the canonical units."""

import math

import numpy as np
import pytest

from rackqc.domain.errors import ReadError
from rackqc.pipeline.ingest.units import factor, to_canonical


@pytest.mark.parametrize("unit, canonical, expected", [
    ("deg", "deg", 1.0),
    ("arcmin", "deg", 1 / 60),
    ("mrad", "deg", 180 / (1000 * math.pi)),
    ("rad", "deg", 180 / math.pi),
    ("um", "um", 1.0),
    ("\u00b5m", "um", 1.0),   # MICRO SIGN
    ("\u03bcm", "um", 1.0),   # GREEK SMALL LETTER MU
    ("mm", "um", 1000.0),
    ("mm", "mm", 1.0),
    ("N", "N", 1.0),
    ("kN", "N", 1000.0),
    ("N*m", "N*m", 1.0),
    ("Nm", "N*m", 1.0),       # pint alone reads this as Avogadro-number metre
    ("s", "s", 1.0),
    (" mm ", "mm", 1.0),
])
def test_factor_of_every_contract_unit(unit, canonical, expected):
    assert factor(unit, canonical) == pytest.approx(expected, rel=1e-12)


def test_factor_is_cached():
    factor.cache_clear()
    factor("arcmin", "deg")
    factor("arcmin", "deg")
    info = factor.cache_info()
    assert (info.hits, info.misses) == (1, 1)


def test_to_canonical_multiplies():
    raw = np.array([1.728, -0.6, 0.0])
    out = to_canonical(raw, "arcmin", "rack_roll", "x.csv")
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, raw / 60, rtol=1e-12)
    np.testing.assert_allclose(to_canonical(raw, "mm", "yoke_position", "x.csv"), raw * 1000)
    np.testing.assert_allclose(to_canonical(raw, "kN", "rack_force", "x.csv"), raw * 1000)


def test_canonical_unit_leaves_values_alone():
    raw = np.array([0.1, 0.2])
    assert to_canonical(raw, "deg", "rack_roll", "x.csv") is raw


@pytest.mark.parametrize("unit, channel, quantity", [
    ("N", "yoke_position", "length"),
    ("mm", "rack_force", "force"),
    ("%", "rack_roll", "angle"),       # dimensionless like an angle in pint, yet no angle
    ("", "pinion_angle", "angle"),
    ("N", "pinion_torque", "torque"),
    ("deg", "time", "time"),
])
def test_wrong_dimension_names_file_channel_and_quantity(unit, channel, quantity):
    with pytest.raises(ReadError) as err:
        to_canonical(np.ones(3), unit, channel, "/in/GS26-00009_rack_drive.csv")
    text = str(err.value)
    assert "GS26-00009_rack_drive.csv" in text
    assert f"column '{channel}'" in text
    assert f"not a unit of {quantity}" in text
    assert f"a {quantity} unit" in text


def test_unknown_unit_with_place_given():
    with pytest.raises(ReadError) as err:
        to_canonical(np.ones(3), "bogus", "rack_roll", "run.tdms", where="channel 'Rack roll'")
    assert str(err.value).startswith("run.tdms: channel 'Rack roll': unknown unit 'bogus'")
    assert "deg, arcmin or mrad" in str(err.value)
