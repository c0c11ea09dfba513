"""Three waves per pinion tooth on the yoke travel (the pinion flank's waviness), as the report's
orders said: a sine and a cosine, so the fit is linear and needs no starting phase."""
import numpy as np

from rackqc.effects.base import Effect, Parameter

WAVES_PER_TOOTH = 3


class Ripple(Effect):
    name = "within_tooth_ripple"
    physics = "the pinion flank's waviness: three waves per tooth on the yoke travel"
    channels = ("yoke_position",)
    parameters = (Parameter("a", "um", 0.0, -20.0, 20.0, amplitude=True, doc="sine part"),
                  Parameter("b", "um", 0.0, -20.0, 20.0, amplitude=True, doc="cosine part"))

    def contribution(self, ctx, params):
        order = WAVES_PER_TOOTH * ctx.product.pinion.teeth * np.radians(np.asarray(ctx.kinematics.pinion_angle_deg, float))
        return {"yoke_position": params["a"] * np.sin(order) + params["b"] * np.cos(order)}
