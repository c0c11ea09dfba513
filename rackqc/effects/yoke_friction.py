"""Yoke guide friction: the rack lags behind, on the other side in each stroke.

Physics
    Friction in the yoke guide and bush holds the rack bar back as it moves: the
    yoke position and the roll stop short of their equilibrium by an amount
    whose sign follows the direction of travel (hysteresis).

Signature in the residual
    yoke position and rack roll: an offset that changes sign with the stroke
    direction, ``a·direction``, independent of position and pinion angle.

Units
    a_yoke in µm, a_roll in deg (amplitudes, signed); contribution in µm / deg.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from rackqc.effects.base import Effect, EffectContext, Parameter


class YokeFriction(Effect):
    name = "yoke_friction"
    physics = "guide friction: yoke travel and roll lag by an offset that follows the stroke direction"
    channels = ("yoke_position", "rack_roll")
    parameters = (
        Parameter("a_yoke", "um", 0.0, -30.0, 30.0, amplitude=True, doc="yoke lag, + while the rack moves to +y"),
        Parameter("a_roll", "deg", 0.0, -0.05, 0.05, amplitude=True, doc="roll lag, + while the rack moves to +y"),
    )

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        direction = np.asarray(ctx.kinematics.direction, dtype=float)
        return {"yoke_position": params["a_yoke"] * direction,
                "rack_roll": params["a_roll"] * direction}
