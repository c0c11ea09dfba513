"""The roll follows the prediction with a gain varying along the stroke."""
import numpy as np

from rackqc.effects.base import Effect, Parameter


class RollGain(Effect):
    name = "roll_gain_along_stroke"
    physics = "the roll follows the predicted roll with a gain varying along the stroke"
    channels = ("rack_roll",)
    parameters = (Parameter("g0", "1", 0.0, -1.0, 1.0, amplitude=True, doc="gain at mid stroke"),
                  Parameter("g1", "1", 0.0, -1.0, 1.0, amplitude=True, doc="gain per half stroke"))

    def contribution(self, ctx, params):
        s = np.asarray(ctx.kinematics.rack_position_mm, float)
        s = s / np.nanmax(np.abs(s))
        return {"rack_roll": (params["g0"] + params["g1"] * s) * np.asarray(ctx.baseline["rack_roll"], float)}
