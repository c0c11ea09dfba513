"""The yoke reading's gain rises in time over the run (the transducer warming up)."""
import numpy as np

from rackqc.effects.base import Effect, Parameter


class YokeGain(Effect):
    name = "yoke_gain_in_time"
    physics = "the yoke reading's gain rises in time over the run"
    channels = ("yoke_position",)
    parameters = (Parameter("g", "1", 0.0, -1.0, 1.0, amplitude=True, doc="gain change over the run"),)

    def contribution(self, ctx, params):
        t = np.asarray(ctx.kinematics.time_s, float)
        yoke = np.asarray(ctx.baseline["yoke_position"], float)
        return {"yoke_position": params["g"] * (t - t[0]) / (t[-1] - t[0]) * (yoke - np.nanmean(yoke))}
