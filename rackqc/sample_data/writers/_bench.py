"""What the two bench writers share: channel order, header keys and unit conversion."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from rackqc.domain.channels import CHANNEL_UNITS, RECORDED
from rackqc.domain.records import BenchMeta

#: Header keys (TDMS root properties, CSV ``# key: value`` lines), in the plant's order.
HEADER_KEYS = ("gear_set_serial", "rack_serial", "pinion_serial", "product", "test", "station",
               "operator", "start_time")

# Size of each unit in the base of its quantity (µm, deg, N, N·m, s). Kept apart
# from the readers' table on purpose: a round trip then checks both.
_SIZE = {
    "um": 1.0, "µm": 1.0, "mm": 1000.0,
    "deg": 1.0, "arcmin": 1.0 / 60.0, "mrad": 0.180 / math.pi,
    "N": 1.0, "kN": 1000.0,
    "N*m": 1.0, "Nm": 1.0,
    "s": 1.0,
}


def header(meta: BenchMeta) -> dict[str, str]:
    """The header of a bench file as text, ``start_time`` in ISO 8601."""
    values = {key: getattr(meta, key) for key in HEADER_KEYS}
    values["start_time"] = meta.start_time.isoformat()
    if meta.pinion_lot is not None:                 # optional: benches that do not record it leave it out
        values["pinion_lot"] = meta.pinion_lot
    return {key: str(value) for key, value in values.items()}


def channel_order(test: str, data: Mapping[str, np.ndarray]) -> list[str]:
    """The channels of ``data`` in the bench's order for ``test``; unknown ones are an error."""
    order = RECORDED[test]
    unknown = set(data) - set(order)
    if unknown:
        raise ValueError(f"channels {sorted(unknown)} are not recorded in a {test} test")
    return [name for name in order if name in data]


def from_canonical(values: np.ndarray, channel: str, unit: str) -> np.ndarray:
    """``values`` in the channel's canonical unit, expressed in ``unit``."""
    canonical = CHANNEL_UNITS[channel]
    if unit not in _SIZE:
        raise ValueError(f"unknown unit {unit!r} for {channel}")
    scale = _SIZE[canonical] / _SIZE[unit]
    values = np.asarray(values, dtype=np.float64)
    return values if scale == 1.0 else values * scale
