"""What an effect is: a small, self-describing physical correction to the baseline.

An effect names the physics it adds, the channels it changes and its
parameters (with units, bounds and starting guesses, as in lmfit), and returns
its contribution to each channel. Construction stores nothing but these
descriptions; fitting lives in ``rackqc.pipeline.diagnose``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Mapping

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry


@dataclass(frozen=True)
class Parameter:
    """One fit parameter. ``amplitude`` marks parameters whose size is checked against truth."""

    name: str
    unit: str
    guess: float
    lower: float
    upper: float
    amplitude: bool = False
    doc: str = ""


@dataclass(frozen=True)
class EffectContext:
    """Everything an effect may look at for one run.

    ``baseline`` maps channel name (``yoke_position`` µm, ``rack_roll`` deg,
    ``rack_force`` N, ``pinion_torque`` N·m) to the baseline model's prediction.
    """

    kinematics: Kinematics
    product: Product
    rack: RackGeometry
    baseline: Mapping[str, np.ndarray] = field(default_factory=dict)


class Effect:
    """Base class of every effect, built-in or plug-in.

    Subclasses set the class attributes and implement :meth:`contribution`.
    """

    name: ClassVar[str]
    physics: ClassVar[str]            # one line: what happens physically
    channels: ClassVar[tuple[str, ...]]
    parameters: ClassVar[tuple[Parameter, ...]]

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        """The change this effect makes to each of its channels, in canonical units."""
        raise NotImplementedError

    def defaults(self) -> dict[str, float]:
        return {p.name: p.guess for p in self.parameters}
