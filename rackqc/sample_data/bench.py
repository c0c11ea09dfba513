"""Bench signals of one run: what the bench records for a gear set.

    channel = model(true rack) + Σ hidden effects + file offset + noise

- model: the analytical model's prediction for the *true* rack (the CMM
  report only estimates it), on the nominal cycle of the test;
- hidden effects: each effect's own ``contribution()`` in the run's file frame;
- file offset: one constant per file on rack roll and yoke position (their zero
  is arbitrary); the pinion angle is the assembly-frame angle plus the file's
  encoder offset, wrapped at 360° on the single-turn encoder of the rack drive;
- noise: Gaussian, the station's σ per channel; the roll encoder then
  quantises to :data:`ROLL_RESOLUTION_DEG`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping, Sequence

import numpy as np

from rackqc.domain.channels import RECORDED
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.effects.base import Effect, EffectContext
from rackqc.physics.geometry import RackGeometry
from rackqc.sample_data.hidden import ar1_noise

ROLL_RESOLUTION_DEG = 0.0002
RATE_HZ = 100.0
#: One σ of the per-file offsets of roll (deg) and yoke (µm).
OFFSET_SIGMA = {"rack_roll": 0.01, "yoke_position": 5.0}
#: Channels that carry noise, in the order the noise is drawn.
NOISY = ("rack_roll", "yoke_position", "rack_force", "pinion_torque")


def nominal_kinematics(product: Product) -> dict[str, Kinematics]:
    """The nominal cycle of each test (seed §3): pinion angle 0 at the start of the stroke."""
    return {"rack_drive": Kinematics.rack_drive(product, stroke_mm=75.0, speed_mm_s=5.0, rate_hz=RATE_HZ),
            "pinion_drive": Kinematics.pinion_drive(product, stroke_mm=75.0, speed_deg_s=30.0, rate_hz=RATE_HZ)}


def in_file_frame(kin: Kinematics, pinion_offset_deg: float) -> Kinematics:
    """The same run with the file encoder's pinion angle (assembly frame + offset, unwrapped)."""
    return replace(kin, pinion_angle_deg=kin.pinion_angle_deg + pinion_offset_deg)


def draw_offsets(test: str, rng: np.random.Generator, pinion_zero_at_start: bool) -> dict[str, float]:
    """The file's constant offsets: roll (deg) and yoke (µm) on rack drives, pinion angle (deg) always."""
    offsets = {"pinion_angle": float(rng.uniform(0.0, 360.0))}
    if test == "rack_drive":
        offsets |= {ch: float(rng.normal(0.0, sigma)) for ch, sigma in OFFSET_SIGMA.items()}
    elif pinion_zero_at_start:
        offsets["pinion_angle"] = 0.0
    return offsets


def bench_channels(product: Product, test: str, kin_file: Kinematics, rack: RackGeometry,
                   baseline: Mapping[str, np.ndarray], effects: Sequence[tuple[Effect, Mapping[str, float]]],
                   offsets: Mapping[str, float], noise: Mapping[str, float],
                   rng: np.random.Generator,
                   coloured: Mapping[str, tuple[float, float]] | None = None) -> dict[str, np.ndarray]:
    """The recorded channels of one run, canonical units, in the bench's channel order.

    ``baseline`` is the model's prediction for the true rack (1-D arrays);
    ``effects`` pairs each hidden effect with its parameters in the file frame;
    ``coloured``: channel -> (φ, σ) of AR(1) sensor noise added to the white noise (slow drift,
    vibration of the transducer), drawn after it so that the white noise is the same with and without.
    """
    recorded = RECORDED[test]
    signal = {ch: np.array(baseline[ch], dtype=float) for ch in NOISY if ch in recorded}
    ctx = EffectContext(kinematics=kin_file, product=product, rack=rack, baseline=baseline)
    for effect, params in effects:
        for ch, values in effect.contribution(ctx, params).items():
            if ch in signal:
                signal[ch] += values
    n = len(kin_file.time_s)
    for ch in signal:
        signal[ch] += offsets.get(ch, 0.0) + rng.normal(0.0, noise[ch], n)
    for ch, (phi, sigma) in (coloured or {}).items():
        if ch in signal:
            signal[ch] += ar1_noise(phi, sigma, n, rng)
    if "rack_roll" in signal:
        signal["rack_roll"] = np.round(signal["rack_roll"] / ROLL_RESOLUTION_DEG) * ROLL_RESOLUTION_DEG
    theta = kin_file.pinion_angle_deg
    signal["pinion_angle"] = np.mod(theta, 360.0) if test == "rack_drive" else theta
    signal["rack_position"] = np.asarray(kin_file.rack_position_mm, dtype=float)
    return {ch: signal[ch] for ch in recorded}
