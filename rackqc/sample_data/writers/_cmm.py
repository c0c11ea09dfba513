"""What a CMM report writer is given: the characteristics and each rack's values."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Sequence


@dataclass(frozen=True)
class Characteristic:
    """One characteristic of the report header.

    ``key`` is the contract key (``HELIX_L_07``); ``unit`` is spelled as the
    file will spell it (``µm``, ``um``, ``deg``, ``°``, ``mm``); ``nominal``,
    ``lower`` and ``upper`` are in that unit, the limits absolute (None: no limit).
    """

    key: str
    unit: str
    nominal: float
    lower: float | None = None
    upper: float | None = None

    @property
    def kind(self) -> str:
        return self.key.rsplit("_", 1)[0]


@dataclass(frozen=True)
class RackMeasurement:
    """One rack's measurement: a value per characteristic, in the header's order and units.

    ``attributes`` are the Q-DAS codes (0 valid, 129 invalid, 255 placeholder,
    256 deleted), all 0 when None. A NaN value is written as an empty field.
    """

    serial: str
    measured_at: datetime
    values: Sequence[float]
    attributes: Sequence[int] | None = None
    batch: str | None = None
    operator: str | None = None
    machine: str | None = None
    gage: str | None = None

    def attribute(self, i: int) -> int:
        return 0 if self.attributes is None else int(self.attributes[i])
