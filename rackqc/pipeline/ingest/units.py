"""Conversion of bench channels from the file's declared unit to the canonical one.

The canonical units are those of :data:`rackqc.domain.records.CHANNEL_UNITS`
(s, mm, deg, µm for yoke, N, N·m). pint parses the unit strings; the factor
for each (declared, canonical) pair is computed once and cached, so converting
a channel is one numpy multiplication.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

import numpy as np
import pint

from rackqc.config import DEFAULT_UNITS
from rackqc.domain.channels import CHANNEL_UNITS
from rackqc.domain.errors import ReadError

#: The one registry of the package: pint registries are costly to build and
#: units of different registries cannot be mixed.
UREG = pint.UnitRegistry()

#: Spellings plants use that pint reads otherwise ("Nm" would be
#: Avogadro-number x metre).
_SPELLINGS = {"Nm": "N*m"}

#: Physical quantity of each canonical unit, for error messages.
_QUANTITY = {"s": "time", "mm": "length", "um": "length", "deg": "angle",
             "N": "force", "N*m": "torque"}

#: Units the contract names per channel, for error messages.
_EXAMPLES = {
    "time": "s",
    "rack_position": "mm",
    "pinion_angle": "deg or rad",
    "rack_roll": "deg, arcmin or mrad",
    "yoke_position": "um, µm or mm",
    "rack_force": "N or kN",
    "pinion_torque": "N*m or Nm",
}


@lru_cache(maxsize=None)
def factor(unit: str, canonical_unit: str) -> float:
    """Multiplier taking values in ``unit`` to ``canonical_unit``.

    Raises ``ValueError`` if ``unit`` is unknown or of another quantity.
    Units are compared by their root units, not by dimensionality, because pint
    treats angles as dimensionless: this keeps ``%`` from passing as an angle.
    """
    spelled = _SPELLINGS.get(unit.strip(), unit.strip())
    try:
        scale, root = UREG.get_root_units(spelled)
    except Exception as exc:  # pint raises several types for unparseable text
        raise ValueError(f"unknown unit '{unit}'") from exc
    canonical_scale, canonical_root = UREG.get_root_units(canonical_unit)
    if root != canonical_root:
        raise ValueError(f"unit '{unit}' is not a unit of {_quantity(canonical_unit)}")
    return float(scale) / float(canonical_scale)


def to_canonical(values, unit: str, channel: str, path: str | Path,
                 where: str | None = None, allowed: Mapping[str, tuple[str, ...]] | None = None) -> np.ndarray:
    """Return ``values`` (declared in ``unit``) in the canonical unit of ``channel``.

    Parameters
    ----------
    values : array-like of float
    unit : str
        Unit as the file declares it, e.g. ``"arcmin"``, ``"µm"``, ``"kN"``.
    channel : str
        Canonical channel name, a key of ``CHANNEL_UNITS``.
    path : str or Path
        The file, for the error message.
    where : str, optional
        Place in the file for the error message; default ``column '<channel>'``.
    allowed : mapping, optional
        Canonical unit code -> spellings accepted (rackqc.config.Settings.units); default
        :data:`rackqc.config.DEFAULT_UNITS`. A unit of the right dimension outside it is refused.

    Returns
    -------
    numpy.ndarray of float64 in ``CHANNEL_UNITS[channel]``. When no conversion
    is needed the input array is returned as is, not copied.
    """
    canonical_unit = CHANNEL_UNITS[channel]
    try:
        f = factor(unit, canonical_unit)
    except ValueError as exc:
        raise ReadError(path, where or f"column '{channel}'", str(exc),
                        f"a {_quantity(canonical_unit)} unit: {_EXAMPLES[channel]}") from None
    spellings = (allowed or DEFAULT_UNITS)[canonical_unit]
    if unit.strip() not in spellings:      # the right dimension, but no bench writes it: inch, furlong
        raise ReadError(path, where or f"column '{channel}'", f"unit '{unit}' is not in the allow-list",
                        f"one of {', '.join(spellings)} (more under [units] in rackqc.toml)")
    values = np.asarray(values, dtype=np.float64)
    if f == 1.0:
        return values
    with np.errstate(over="ignore"):     # an overflow is inf, which the reader then rejects by name
        return values * f


def _quantity(canonical_unit: str) -> str:
    return _QUANTITY.get(canonical_unit, canonical_unit)
