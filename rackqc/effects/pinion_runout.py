"""Pinion runout: an eccentric pinion moves the centre distance once per revolution.

Physics
    The pinion's pitch circle is off its bearing axis by the eccentricity e.
    The yoke spring keeps the rack in double-flank contact, so the rack follows
    the pitch circle and the yoke travel gains the radial component of the
    offset along the centre line.

Signature in the residual
    yoke position: ``e·cos(θ + ψ)``, once per pinion revolution, locked to the
    pinion angle θ whatever the rack position.

Units
    e in µm (amplitude, ≥ 0), ψ in deg, measured from the file's pinion-angle
    zero (arbitrary per file, see ``docs/formats.md``); contribution in µm.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from rackqc.domain.kinematics import wrap_deg
from rackqc.effects.base import EffectContext, Parameter
from rackqc.effects.pinion_locked import PinionLockedEffect


class PinionRunout(PinionLockedEffect):
    name = "pinion_runout"
    physics = "eccentric pinion: the centre distance varies once per pinion revolution"
    channels = ("yoke_position",)
    parameters = (
        Parameter("e", "um", 5.0, 0.0, 100.0, amplitude=True, doc="eccentricity of the pitch circle"),
        Parameter("psi", "deg", 0.0, -180.0, 180.0, doc="phase: the pinion angle θ = −ψ is the high point"),
    )

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        theta = np.radians(ctx.kinematics.pinion_angle_deg + params["psi"])
        return {"yoke_position": params["e"] * np.cos(theta)}

    def shift_pinion_zero(self, params: Mapping[str, float], offset_deg: float) -> dict[str, float]:
        # e·cos(θ + ψ) = e·cos(θ' + ψ') with θ' = θ + offset  =>  ψ' = ψ − offset
        return {"e": float(params["e"]), "psi": wrap_deg(params["psi"] - offset_deg)}
