"""Sample plug-in: the bench frame rings, a sinusoid in time on the yoke.

One file and nothing else, as a user writes it (docs/effects.md); the contract
test loads it from this folder, the diagnosis proof copies it into a fresh one.
"""

import numpy as np

from rackqc.effects import Effect, Parameter

FREQUENCY_HZ = 2.3


class BenchVibration(Effect):
    name = "bench_vibration"
    physics = f"the bench frame rings at {FREQUENCY_HZ} Hz: the yoke reading oscillates in time"
    channels = ("yoke_position",)
    parameters = (
        Parameter("amplitude", "um", 2.0, 0.0, 10.0, amplitude=True, doc="vibration amplitude at the yoke"),
        Parameter("phase", "deg", 0.0, -180.0, 180.0, doc="phase at t = 0"),
    )

    def contribution(self, ctx, params):
        t = np.asarray(ctx.kinematics.time_s, dtype=float)
        arg = 2 * np.pi * FREQUENCY_HZ * t + np.radians(params["phase"])
        return {"yoke_position": params["amplitude"] * np.sin(arg)}
