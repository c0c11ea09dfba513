"""Transducer thermal drift: the yoke transducer's zero creeps during the run.

Physics
    The yoke displacement transducer (and its fixture) warms up on the bench, so
    its reading drifts at a steady rate over the minute of a test.

Signature in the residual
    yoke position: ``rate·(t − t_mid)``, linear in time and not in rack
    position, so the up- and down-strokes disagree at the same position by an
    amount growing toward the start of the cycle.

Units
    rate in µm/s (amplitude, signed); t in s, t_mid the middle of the run's
    time span, so that the constant part stays with the file's yoke offset;
    contribution in µm.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from rackqc.effects.base import Effect, EffectContext, Parameter


class ThermalDrift(Effect):
    name = "thermal_drift"
    physics = "yoke transducer drifts linearly in time during the run"
    channels = ("yoke_position",)
    parameters = (
        Parameter("rate", "um/s", 0.0, -2.0, 2.0, amplitude=True, doc="drift rate of the yoke reading"),
    )

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        t = np.asarray(ctx.kinematics.time_s, dtype=float)
        t_mid = 0.5 * (t.min() + t.max()) if t.size else 0.0
        return {"yoke_position": params["rate"] * (t - t_mid)}
