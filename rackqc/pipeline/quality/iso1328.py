"""Flank tolerance classes of ISO 1328-1:2013 and the class a rack's deviations earn.

Classes A = 1 (finest) .. 11, one step of √2 between classes, class 5 the base:

    f_pT  = (0.001 d + 0.4 m_n + 5)                  · √2^(A−5)   single pitch, formula (5)
    F_pT  = (0.002 d + 0.55 √d + 0.7 m_n + 12)       · √2^(A−5)   cumulative pitch, (6)
    f_HαT = (0.4 m_n + 0.001 d + 4)                  · √2^(A−5)   profile slope, (7)
    f_HβT = (0.05 √d + 0.35 √b + 4)                  · √2^(A−5)   helix slope, (10)

µm, with d the reference diameter, m_n the normal module, b the face width
(mm). The factor multiplies the unrounded class-5 value, and only then is the
result rounded (§5.2.3): above 10 µm to 1 µm, from 5 to 10 µm to 0.5 µm,
below 5 µm to 0.1 µm. Sources and the one disagreement found: docs/quality.md.

A rack has no reference diameter; d is the mating pinion's, z m_n / cos β.
A product file may replace any formula by a table (``[quality.tolerances_um]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from rackqc.domain.product import Product
from rackqc.pipeline.quality.deviations import RackDeviations
from rackqc.pipeline.quality.settings import CHARACTERISTICS, CLASSES, quality_settings

#: Class reported for a deviation larger than the class-11 tolerance (shown as ">11").
WORSE_THAN_11 = 12

#: ISO 1328-1:2013 clause 1: the formulas hold only here and "shall not be extrapolated".
SCOPE = {"teeth": (5, 1000), "reference_diameter_mm": (5.0, 15000.0),
         "normal_module_mm": (0.5, 70.0), "face_width_mm": (4.0, 1200.0), "helix_angle_deg": (0.0, 45.0)}


def class_factor(flank_class):
    """√2^(A − 5): tolerance of class A over that of class 5 (ISO 1328-1:2013 §5.2.2)."""
    a = np.asarray(flank_class)
    if not np.isin(a, CLASSES).all():
        raise ValueError(f"flank tolerance class must be an integer 1..11, got {flank_class!r}")
    return math.sqrt(2.0) ** (a - 5)


def round_tolerance_um(value_um):
    """ISO 1328-1:2013 §5.2.3 rounding, µm: > 10 to 1, 5..10 to 0.5, < 5 to 0.1.

    Halves go up (12.5 -> 13, 7.25 -> 7.5): the standard names the steps, not
    the tie rule. A millionth of a step absorbs the binary error of ties such as 4.45.
    """
    v = np.asarray(value_um, dtype=float)
    step = np.where(v > 10.0, 1.0, np.where(v >= 5.0, 0.5, 0.1))
    # Round again to 0.1 so that 4.1 comes back as 4.1, not 4.1000000000000005.
    return np.round(np.floor(v / step + 0.5 + 1e-6) * step, 1)


def _finish(raw, rounded: bool):
    return round_tolerance_um(raw) if rounded else raw


def single_pitch_tolerance_um(flank_class, reference_diameter_mm, normal_module_mm, rounded=True):
    """f_pT, µm, formula (5)."""
    d, m = reference_diameter_mm, normal_module_mm
    return _finish((0.001 * d + 0.4 * m + 5.0) * class_factor(flank_class), rounded)


def cumulative_pitch_tolerance_um(flank_class, reference_diameter_mm, normal_module_mm, rounded=True):
    """F_pT, µm, formula (6)."""
    d, m = reference_diameter_mm, normal_module_mm
    return _finish((0.002 * d + 0.55 * math.sqrt(d) + 0.7 * m + 12.0) * class_factor(flank_class), rounded)


def profile_slope_tolerance_um(flank_class, reference_diameter_mm, normal_module_mm, rounded=True):
    """f_HαT, µm, formula (7): a ± limit on the profile slope deviation."""
    d, m = reference_diameter_mm, normal_module_mm
    return _finish((0.4 * m + 0.001 * d + 4.0) * class_factor(flank_class), rounded)


def helix_slope_tolerance_um(flank_class, reference_diameter_mm, face_width_mm, rounded=True):
    """f_HβT, µm, formula (10): a ± limit on the helix slope deviation."""
    d, b = reference_diameter_mm, face_width_mm
    return _finish((0.05 * math.sqrt(d) + 0.35 * math.sqrt(b) + 4.0) * class_factor(flank_class), rounded)


#: Characteristic (``[quality.tolerances_um]`` key) -> its ISO formula.
TOLERANCE_FUNCTIONS: dict[str, Callable] = {
    "single_pitch": single_pitch_tolerance_um,
    "cumulative_pitch": cumulative_pitch_tolerance_um,
    "profile_slope": profile_slope_tolerance_um,
    "helix_slope": helix_slope_tolerance_um,
}


def tolerance_table_um(tolerance_fn: Callable, **geometry) -> np.ndarray:
    """Rounded tolerance of classes 1..11, µm, shape (11,)."""
    return np.asarray(tolerance_fn(np.asarray(CLASSES), **geometry), dtype=float)


def class_from_table(deviation_um, table_um) -> np.ndarray:
    """Best class whose tolerance is ≥ |deviation|, vectorised over deviations.

    table_um: tolerances of classes 1..11 (non-decreasing). Returns floats:
    1..11, WORSE_THAN_11 above class 11, NaN where the deviation is NaN (unknown).
    """
    dev = np.abs(np.asarray(deviation_um, dtype=float))
    table = np.asarray(table_um, dtype=float)
    # Classes passed over are those whose tolerance the deviation exceeds.
    classes = 1.0 + np.sum(table < dev[..., None], axis=-1)
    return np.where(np.isnan(dev), np.nan, classes)


def grade(deviation_um: float, tolerance_fn: Callable, **geometry) -> int | None:
    """Best flank tolerance class 1..11 for one deviation (µm), 12 for ">11", None if unknown (NaN).

    tolerance_fn: one of the ``*_tolerance_um`` functions; geometry: its
    keyword arguments other than the class, e.g. reference_diameter_mm=15.58,
    normal_module_mm=2.0.
    """
    if np.ndim(deviation_um) != 0:
        raise ValueError("grade() takes one deviation; use class_from_table() for arrays")
    return as_class(class_from_table(deviation_um, tolerance_table_um(tolerance_fn, **geometry)))


def as_class(value) -> int | None:
    """A class from the float arrays here as a Python int, None when unknown."""
    return None if np.isnan(value) else int(value)


def pinion_reference_diameter_mm(product: Product) -> float:
    """d for the formulas: ``[quality] reference_diameter_mm``, else the mating pinion's z m_n / cos β."""
    override = quality_settings(product).reference_diameter_mm
    if override is not None:
        return override
    return product.pinion.teeth * product.rack.normal_module_mm / math.cos(math.radians(product.pinion.helix_angle_deg))


def rack_tolerance_tables_um(product: Product) -> dict[str, np.ndarray]:
    """Tolerance of classes 1..11 per characteristic, µm: the product's table, else ISO 1328-1.

    Raises ValueError where the ISO formula would be used outside its scope.
    """
    tables = quality_settings(product).tolerances_um
    d = pinion_reference_diameter_mm(product)
    geometry = {
        "single_pitch": {"reference_diameter_mm": d, "normal_module_mm": product.rack.normal_module_mm},
        "cumulative_pitch": {"reference_diameter_mm": d, "normal_module_mm": product.rack.normal_module_mm},
        "profile_slope": {"reference_diameter_mm": d, "normal_module_mm": product.rack.normal_module_mm},
        "helix_slope": {"reference_diameter_mm": d, "face_width_mm": product.rack.face_width_mm},
    }
    out = {}
    for name in CHARACTERISTICS:
        if name in tables:
            out[name] = np.asarray(tables[name], dtype=float)
            continue
        _check_scope(product, name, d)
        out[name] = tolerance_table_um(TOLERANCE_FUNCTIONS[name], **geometry[name])
    return out


def _check_scope(product: Product, characteristic: str, d: float) -> None:
    values = {"teeth": product.pinion.teeth, "reference_diameter_mm": d,
              "normal_module_mm": product.rack.normal_module_mm, "face_width_mm": product.rack.face_width_mm,
              "helix_angle_deg": product.pinion.helix_angle_deg}
    for key, (lo, hi) in SCOPE.items():
        if not lo <= values[key] <= hi:
            raise ValueError(f"product {product.id}: {key} = {values[key]:g} is outside ISO 1328-1:2013 "
                             f"scope {lo:g}..{hi:g}; give [quality.tolerances_um] {characteristic} = [11 values]")


@dataclass(frozen=True, eq=False)
class RackGrades:
    """Flank tolerance class per characteristic: floats 1..11, 12 for ">11", NaN unknown.

    Scalars for one rack, arrays (n_racks,) for many; ``tables_um`` are the
    tolerances (classes 1..11, µm) the classes were read from.
    """

    single_pitch: np.ndarray
    cumulative_pitch: np.ndarray
    profile_slope: np.ndarray
    helix_slope: np.ndarray
    tables_um: dict[str, np.ndarray]

    @property
    def overall(self) -> np.ndarray:
        """The worst characteristic's class; NaN (unknown) if any characteristic is unknown."""
        return np.max(np.stack([getattr(self, name) for name in CHARACTERISTICS]), axis=0)


def rack_grades(product: Product, deviations: RackDeviations) -> RackGrades:
    """Classes of fp, Fp, fHα and fHβ (each the rack's worse flank) against the product's tables."""
    tables = rack_tolerance_tables_um(product)
    values = {"single_pitch": deviations.single_pitch_um, "cumulative_pitch": deviations.cumulative_pitch_um,
              "profile_slope": deviations.profile_slope_um, "helix_slope": deviations.helix_slope_um}
    return RackGrades(**{name: class_from_table(values[name], tables[name]) for name in CHARACTERISTICS},
                      tables_um=tables)
