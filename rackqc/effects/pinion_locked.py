"""What the pinion-locked effects share: which tooth is in mesh, and frame shifts.

The pinion angle zero is arbitrary in every bench file (``docs/formats.md``),
so effects locked to the pinion are written in *the file's* pinion-angle frame:
tooth 1 is the tooth in mesh at θ = 0 of that file, tooth k at
θ = (k − 1)·360°/z, and a runout phase ψ is measured from that file's zero.
The same physical pinion seen through another file's encoder zero has other
parameters; :meth:`PinionLockedEffect.shift_pinion_zero` converts them.
"""

from __future__ import annotations

from typing import ClassVar, Mapping

import numpy as np

from rackqc.domain.kinematics import shift_tooth_values, tooth_pattern
from rackqc.domain.product import Product
from rackqc.effects.base import Effect, EffectContext, Parameter


class PinionLockedEffect(Effect):
    """An effect whose signal is locked to the pinion angle."""

    def shift_pinion_zero(self, params: Mapping[str, float], offset_deg: float) -> dict[str, float]:
        """Parameters of the same physical effect in a frame whose pinion angle is θ + ``offset_deg``."""
        raise NotImplementedError


class PerToothEffect(PinionLockedEffect):
    """One deviation per pinion tooth, as a pattern repeating every revolution.

    Subclasses set ``prefix``, ``unit``, ``bound`` and ``tooth_doc``; the
    parameters ``<prefix>_01 .. <prefix>_z`` are made for ``teeth`` teeth.
    The class in the registry is built for ``DEFAULT_TEETH``; use
    :meth:`for_product` (or :meth:`for_teeth`) for a pinion of another tooth count.

    The mean over the teeth is a constant, indistinguishable from the file's
    channel offset; only the pattern around it is observable.
    """

    DEFAULT_TEETH: ClassVar[int] = 7
    teeth: ClassVar[int] = DEFAULT_TEETH
    prefix: ClassVar[str]
    unit: ClassVar[str]
    bound: ClassVar[float]
    tooth_doc: ClassVar[str]

    _by_teeth: ClassVar[dict[int, type]]

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "prefix" in cls.__dict__:
            # A new kind of per-tooth effect: its own cache of tooth-count variants.
            cls._by_teeth = {cls.teeth: cls}
        if hasattr(cls, "prefix"):
            cls.parameters = tuple(
                Parameter(cls.param_name(k), cls.unit, 0.0, -cls.bound, cls.bound, amplitude=True,
                          doc=f"{cls.tooth_doc}, tooth {k + 1}")
                for k in range(cls.teeth))

    @classmethod
    def param_name(cls, k: int) -> str:
        """Name of the parameter of tooth k (0-based)."""
        return f"{cls.prefix}_{k + 1:02d}"

    @classmethod
    def for_teeth(cls, teeth: int) -> type["PerToothEffect"]:
        """This effect for a pinion of ``teeth`` teeth (same name, ``teeth`` parameters)."""
        base = next(c for c in cls.__mro__ if "prefix" in c.__dict__)
        if teeth not in base._by_teeth:
            base._by_teeth[teeth] = type(f"{base.__name__}{teeth}", (base,), {"teeth": teeth,
                                                                              "__module__": base.__module__})
        return base._by_teeth[teeth]

    @classmethod
    def for_product(cls, product: Product) -> type["PerToothEffect"]:
        return cls.for_teeth(product.pinion.teeth)

    def tooth_values(self, params: Mapping[str, float]) -> np.ndarray:
        return np.array([params[self.param_name(k)] for k in range(self.teeth)], dtype=float)

    def pattern(self, ctx: EffectContext, params: Mapping[str, float]) -> np.ndarray:
        """The per-tooth values along the run, in the parameters' unit."""
        if ctx.product.pinion.teeth != self.teeth:
            raise ValueError(
                f"effect '{self.name}' is set up for a pinion of {self.teeth} teeth, product "
                f"'{ctx.product.id}' has {ctx.product.pinion.teeth}: use "
                f"{type(self).__name__}.for_product(product)")
        return tooth_pattern(ctx.kinematics.pinion_angle_deg, self.tooth_values(params))

    def shift_pinion_zero(self, params: Mapping[str, float], offset_deg: float) -> dict[str, float]:
        shifted = shift_tooth_values(self.tooth_values(params), offset_deg)
        return {self.param_name(k): float(v) for k, v in enumerate(shifted)}
