"""The effects rackqc ships with: the table of physics.md, one module each."""

from __future__ import annotations

from rackqc.domain.product import Product
from rackqc.effects.base import Effect
from rackqc.effects.pinion_helix import PinionHelix
from rackqc.effects.pinion_pitch import PinionPitch
from rackqc.effects.pinion_runout import PinionRunout
from rackqc.effects.rack_bow import RackBow
from rackqc.effects.thermal_drift import ThermalDrift
from rackqc.effects.yoke_friction import YokeFriction

#: Effect name -> class. Per-tooth effects are built for a 7-tooth pinion; see :func:`for_product`.
BUILTIN_EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (PinionRunout, PinionPitch, PinionHelix, YokeFriction, ThermalDrift, RackBow)
}


def for_product(effect: type[Effect], product: Product) -> Effect:
    """An instance of ``effect`` whose parameters fit ``product`` (per-tooth effects: one per pinion tooth)."""
    adapt = getattr(effect, "for_product", None)
    return (adapt(product) if adapt else effect)()
