"""Physical effects the baseline models leave out, one module each, and the API to write one.

A plug-in author needs only this package's face (docs/effects.md)::

    from rackqc.effects import Effect, Parameter      # any effect
    from rackqc.effects import PerToothEffect         # a pattern per pinion tooth, locked to the pinion
"""

from rackqc.effects.base import Effect, EffectContext, Parameter
from rackqc.effects.pinion_locked import PerToothEffect, PinionLockedEffect

__all__ = ["Effect", "EffectContext", "Parameter", "PerToothEffect", "PinionLockedEffect"]
