"""Each built-in effect has the signature physics.md gives it, and the Effect contract."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics, shift_tooth_values, tooth_pattern
from rackqc.domain.product import read_product
from rackqc.effects.base import Effect, EffectContext
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.effects.pinion_helix import PinionHelix, roll_per_helix_deviation
from rackqc.effects.pinion_pitch import PinionPitch
from rackqc.effects.pinion_runout import PinionRunout
from rackqc.effects.rack_bow import RackBow
from rackqc.effects.thermal_drift import ThermalDrift
from rackqc.effects.yoke_friction import YokeFriction
from rackqc.physics.geometry import RackGeometry

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture(scope="module")
def product():
    return read_product(DATA / "products" / "RP7-M20.toml")


def context(product, kin: Kinematics) -> EffectContext:
    return EffectContext(kinematics=kin, product=product, rack=RackGeometry.perfect(product))


@pytest.fixture(scope="module")
def rack_drive(product):
    return context(product, Kinematics.rack_drive(product, pinion_zero_deg=123.0))


def strokes(ctx: EffectContext, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Up- and down-stroke values at the same rack positions (the down stroke reversed)."""
    up = ctx.kinematics.direction > 0
    return values[up], values[~up][::-1]


def test_registry_holds_the_six_effects_of_physics_md():
    assert set(BUILTIN_EFFECTS) == {"pinion_runout", "pinion_pitch", "pinion_helix",
                                    "yoke_friction", "thermal_drift", "rack_bow"}
    for name, cls in BUILTIN_EFFECTS.items():
        assert issubclass(cls, Effect) and cls.name == name
        assert cls.physics and "\n" not in cls.physics
        assert "Signature in the residual" in sys.modules[cls.__module__].__doc__
        assert any(p.amplitude for p in cls.parameters)
        for p in cls.parameters:
            assert p.unit and p.lower <= p.guess <= p.upper


@pytest.mark.parametrize("name", sorted(BUILTIN_EFFECTS))
def test_contribution_covers_its_channels_with_finite_arrays(name, product, rack_drive):
    effect = for_product(BUILTIN_EFFECTS[name], product)
    rng = np.random.default_rng(1)
    params = {p.name: rng.uniform(p.lower, p.upper) for p in effect.parameters}
    out = effect.contribution(rack_drive, params)
    n = len(rack_drive.kinematics.time_s)
    assert set(out) == set(effect.channels)
    for values in out.values():
        assert values.shape == (n,) and np.all(np.isfinite(values))
    # the guesses are a neutral start for the amplitudes: no signal at zero amplitude
    zero = {p.name: (0.0 if p.amplitude else p.guess) for p in effect.parameters}
    for values in effect.contribution(rack_drive, zero).values():
        assert np.allclose(values, 0.0)


def test_runout_is_e_cos_theta_plus_psi_once_per_revolution(product, rack_drive):
    out = PinionRunout().contribution(rack_drive, {"e": 12.0, "psi": 40.0})["yoke_position"]
    theta = rack_drive.kinematics.pinion_angle_deg
    assert np.allclose(out, 12.0 * np.cos(np.radians(theta + 40.0)))
    # locked to the pinion angle: one more revolution, the same value
    shifted = context(product, Kinematics(rack_drive.kinematics.time_s, rack_drive.kinematics.rack_position_mm,
                                          rack_drive.kinematics.direction, theta + 360.0))
    assert np.allclose(PinionRunout().contribution(shifted, {"e": 12.0, "psi": 40.0})["yoke_position"], out)
    up, down = strokes(rack_drive, out)
    assert np.allclose(up, down)       # the pinion angle returns with the rack


def test_runout_phase_follows_the_pinion_zero(rack_drive, product):
    effect = PinionRunout()
    params = {"e": 8.0, "psi": 170.0}
    kin = rack_drive.kinematics
    moved = context(product, Kinematics(kin.time_s, kin.rack_position_mm, kin.direction, kin.pinion_angle_deg + 25.0))
    new = effect.shift_pinion_zero(params, 25.0)
    assert -180.0 < new["psi"] <= 180.0
    assert np.allclose(effect.contribution(moved, new)["yoke_position"],
                       effect.contribution(rack_drive, params)["yoke_position"])


def test_tooth_pattern_is_continuous_periodic_and_hits_each_tooth():
    values = np.array([1.0, -2.0, 0.5, 3.0, -1.0, 0.0, -1.5])
    z = len(values)
    nodes = np.arange(z) * 360.0 / z
    assert np.allclose(tooth_pattern(nodes, values), values)
    assert np.allclose(tooth_pattern(nodes + 720.0, values), values)
    assert np.allclose(tooth_pattern(nodes - 360.0, values), values)
    step = 0.01
    fine = np.arange(-360.0, 720.0, step)
    jumps = np.abs(np.diff(tooth_pattern(fine, values)))
    slope = np.abs(np.diff(np.append(values, values[0]))).max() / (360.0 / z)
    assert jumps.max() <= slope * step * (1 + 1e-6)          # continuous, also across 0 and 360
    assert tooth_pattern(np.array([360.0 / z / 2]), values)[0] == pytest.approx(values[:2].mean())


def test_whole_tooth_shift_reindexes_and_any_shift_keeps_the_nodes():
    values = np.arange(7.0)
    assert np.allclose(shift_tooth_values(values, 360.0 / 7), np.roll(values, 1))
    theta = np.linspace(0, 1000, 777)
    shifted = shift_tooth_values(values, 10.0)
    nodes = np.arange(7) * 360.0 / 7
    assert np.allclose(tooth_pattern(nodes, shifted), tooth_pattern(nodes - 10.0, values))
    assert np.allclose(tooth_pattern(theta, shift_tooth_values(values, 3 * 360.0 / 7)),
                       tooth_pattern(theta - 3 * 360.0 / 7, values))


def test_pinion_pitch_repeats_every_revolution_tooth_by_tooth(product, rack_drive):
    effect = PinionPitch()
    assert [p.name for p in effect.parameters] == [f"fp_{k:02d}" for k in range(1, 8)]
    fp = {f"fp_{k:02d}": v for k, v in enumerate([3.0, -2.0, 1.0, 0.0, -4.0, 2.5, -0.5], start=1)}
    out = effect.contribution(rack_drive, fp)["yoke_position"]
    theta = rack_drive.kinematics.pinion_angle_deg
    expected = tooth_pattern(theta, np.array(list(fp.values()))) / (2 * math.tan(math.radians(20.0)))
    assert np.allclose(out, expected)
    # same pinion angle modulo 360 -> same value
    order = np.argsort(np.mod(theta, 360.0))
    assert np.allclose(np.interp(np.mod(theta, 360.0), np.mod(theta, 360.0)[order], out[order]), out, atol=0.05)


def test_per_tooth_effects_follow_the_product_tooth_count(product, rack_drive):
    nine = product.model_copy(update={"pinion": product.pinion.model_copy(update={"teeth": 9})})
    cls = PinionPitch.for_product(nine)
    assert cls.name == "pinion_pitch" and len(cls.parameters) == 9 and PinionPitch.for_teeth(7) is PinionPitch
    assert len(for_product(PinionHelix, nine).parameters) == 9
    ctx9 = context(nine, Kinematics.rack_drive(nine))
    assert cls().contribution(ctx9, cls().defaults())["yoke_position"].shape == ctx9.kinematics.time_s.shape
    with pytest.raises(ValueError, match="for_product"):
        PinionPitch().contribution(ctx9, PinionPitch().defaults())


def test_pinion_helix_rolls_by_eq15_factor_per_tooth(product, rack_drive):
    factor = roll_per_helix_deviation(product)
    assert factor == pytest.approx(-1 / (2 * math.tan(math.radians(20)) * math.cos(math.radians(26))))
    params = {f"dbeta_{k:02d}": 0.0 for k in range(1, 8)}
    params["dbeta_03"] = 0.004
    roll = PinionHelix().contribution(rack_drive, params)["rack_roll"]
    theta = np.mod(rack_drive.kinematics.pinion_angle_deg, 360.0)
    peak = theta[np.argmax(np.abs(roll))]
    assert peak == pytest.approx(2 * 360.0 / 7, abs=0.5)        # tooth 3 in mesh at 2 tooth pitches
    assert np.abs(roll).max() == pytest.approx(0.004 * abs(factor), rel=1e-3)


def test_yoke_friction_flips_sign_with_direction(rack_drive):
    out = YokeFriction().contribution(rack_drive, {"a_yoke": 3.0, "a_roll": -0.003})
    for channel, a in (("yoke_position", 3.0), ("rack_roll", -0.003)):
        up, down = strokes(rack_drive, out[channel])
        assert np.allclose(up, a) and np.allclose(down, -a)


def test_thermal_drift_is_linear_in_time_so_strokes_disagree(rack_drive):
    out = ThermalDrift().contribution(rack_drive, {"rate": 0.1})["yoke_position"]
    t = rack_drive.kinematics.time_s
    assert np.allclose(np.diff(out) / np.diff(t), 0.1)
    assert out.mean() == pytest.approx(0.0, abs=1e-9)
    up, down = strokes(rack_drive, out)
    gap = down - up
    # the down stroke comes later at every position, later the closer to the cycle start
    assert np.all(gap > 0) and gap[0] == pytest.approx(0.1 * t[-1], rel=1e-3)


def test_rack_bow_is_smooth_in_position_and_the_same_both_strokes(product, rack_drive):
    out = RackBow().contribution(rack_drive, {"bow": 10.0, "s_bow": 2.0})["yoke_position"]
    up, down = strokes(rack_drive, out)
    assert np.allclose(up, down)
    s = rack_drive.kinematics.rack_position_mm
    assert np.allclose(np.polyval(np.polyfit(s, out, 3), s), out)   # low order: a cubic
    half = (product.rack.tooth_spaces - 1) * product.transverse_pitch_mm / 2
    at = context(product, Kinematics(np.zeros(3), np.array([-half, 0.0, half]), np.ones(3, int), np.zeros(3)))
    centre_and_ends = RackBow().contribution(at, {"bow": 10.0, "s_bow": 2.0})["yoke_position"]
    assert np.allclose(centre_and_ends, [0.0, 10.0, 0.0])
