"""Pinion helix (lead) deviations: each tooth tilts the flanks the rack must follow.

Physics
    A pinion tooth whose two flanks differ in helix angle by Δβ_k (the helix
    deviation of its right-hand contact flank minus that of its left-hand one,
    i.e. a tooth that is wedge-shaped along the face width) seats in the rack
    space like a rack space whose β_R − β_L is Δβ_k: the rack bar rolls by
    ``−Δβ_k / ((tan α_R + tan α_L)·cos β)``, seed eq. 15 at the nominal α_n, β.

Signature in the residual
    rack roll: a tooth-by-tooth pattern repeating every pinion revolution.

Units
    ``dbeta_01 .. dbeta_z`` are per-tooth helix deviations in deg (amplitudes,
    not roll angles: with α_n = 20°, β = 26° one deg of Δβ gives −1.53 deg
    of roll); tooth 1 is in mesh at the file's pinion angle θ = 0; contribution
    in deg of roll. The mean over the teeth equals a roll offset.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from rackqc.domain.product import Product
from rackqc.effects.base import EffectContext
from rackqc.effects.pinion_locked import PerToothEffect


def roll_per_helix_deviation(product: Product) -> float:
    """deg of rack roll per deg of flank helix difference, −1 / (2 tan α_n cos β) (seed eq. 15)."""
    alpha = math.radians(product.rack.normal_pressure_angle_deg)
    beta = math.radians(product.rack.helix_angle_deg)
    return -1.0 / (2.0 * math.tan(alpha) * math.cos(beta))


class PinionHelix(PerToothEffect):
    name = "pinion_helix"
    physics = "pinion helix deviations: each tooth in mesh rolls the rack bar by its own amount"
    channels = ("rack_roll",)
    prefix = "dbeta"
    unit = "deg"
    bound = 0.1
    tooth_doc = "helix deviation difference between the tooth's flanks"

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        return {"rack_roll": roll_per_helix_deviation(ctx.product) * self.pattern(ctx, params)}
