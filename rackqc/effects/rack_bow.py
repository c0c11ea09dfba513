"""Rack bow: a bar that is not straight lifts the yoke smoothly along the stroke.

Physics
    A rack bar bent in heat treatment (straightness deviation) carries its teeth
    off the straight line between its ends; the section on the pinion sets the
    centre distance, so the yoke traces the bar's shape as the rack moves.

Signature in the residual
    yoke position: smooth and of low order in rack position s, the same in
    both strokes (no time, direction or pinion-angle dependence):
    ``bow·(1 − x²) + s_bow·(3√3/2)·x·(1 − x²)`` with x = 2s/L, L the distance
    between the first and the last tooth-space centres of the product, so both
    terms vanish at the ends of the toothing; bow is the height at the centre,
    s_bow the peak of the S-shaped (cubic) part.

Units
    bow, s_bow in µm (amplitudes, signed); s in mm; contribution in µm.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from rackqc.effects.base import Effect, EffectContext, Parameter

#: Makes the peak of x(1 − x²) on [−1, 1] (at x = 1/√3) equal to 1.
_S_PEAK = 3.0 * math.sqrt(3.0) / 2.0


class RackBow(Effect):
    name = "rack_bow"
    physics = "bent rack bar: the yoke follows the bar's low-order shape along the stroke"
    channels = ("yoke_position",)
    parameters = (
        Parameter("bow", "um", 0.0, -50.0, 50.0, amplitude=True, doc="height of the bow at the rack centre"),
        Parameter("s_bow", "um", 0.0, -50.0, 50.0, amplitude=True, doc="peak of the S-shaped part"),
    )

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        length = (ctx.product.rack.tooth_spaces - 1) * ctx.product.transverse_pitch_mm
        x = 2.0 * np.asarray(ctx.kinematics.rack_position_mm, dtype=float) / length
        shape = 1.0 - x * x
        return {"yoke_position": params["bow"] * shape + params["s_bow"] * _S_PEAK * x * shape}
