"""A dent at the tooth space the report said stands out (its label, counted from 1): a bump of the
yoke travel a third of a rack pitch wide where that space meshes."""
import numpy as np

from rackqc.effects.base import Effect, Parameter

SPACE = 7


class Dent(Effect):
    name = "space_dent"
    physics = "a dent at one tooth space the CMM did not see: a local bump of the yoke travel"
    channels = ("yoke_position",)
    parameters = (Parameter("depth", "um", 0.0, -50.0, 50.0, amplitude=True, doc="bump height"),)

    def contribution(self, ctx, params):
        s = np.asarray(ctx.kinematics.rack_position_mm, float)
        centre = float(np.asarray(ctx.rack.position_mm, float)[SPACE - 1])
        width = ctx.product.transverse_pitch_mm / 3.0
        return {"yoke_position": params["depth"] * np.exp(-0.5 * ((s - centre) / width) ** 2)}
