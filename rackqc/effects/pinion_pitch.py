"""Pinion single-pitch deviations: each tooth meshes a little off its place.

Physics
    A pinion tooth whose flanks stand off their nominal place along the pitch
    line by f_p,k (single pitch / tooth thickness deviation) pushes the rack out
    by f_p,k / (2 tan α_n) under double-flank contact, the pitch term of seed
    eq. 16 applied to the pinion. Signed: a tooth that stands wide pushes the
    rack out, one that stands narrow lets it in.

Signature in the residual
    yoke position: a tooth-by-tooth pattern repeating every pinion revolution,
    the value of the tooth in mesh, linearly interpolated between neighbours.

Units
    ``fp_01 .. fp_z`` in µm (amplitudes); tooth 1 is in mesh at the file's
    pinion angle θ = 0, tooth k at (k − 1)·360°/z; contribution in µm. The mean
    over the teeth equals a yoke offset and is not observable.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from rackqc.effects.base import EffectContext
from rackqc.effects.pinion_locked import PerToothEffect


class PinionPitch(PerToothEffect):
    name = "pinion_pitch"
    physics = "pinion single-pitch deviations: each tooth in mesh moves the centre distance by its own amount"
    channels = ("yoke_position",)
    prefix = "fp"
    unit = "um"
    bound = 30.0
    tooth_doc = "single pitch deviation f_p"

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        alpha = math.radians(ctx.product.rack.normal_pressure_angle_deg)
        return {"yoke_position": self.pattern(ctx, params) / (2.0 * math.tan(alpha))}
