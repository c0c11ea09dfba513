"""Flank deviations of a rack in the terms of ISO 1328-1, from its CMM values.

A rack is a gear of infinite radius: its flanks are planes, so its profile and
helix traces are straight lines and every deviation is a length in µm:

- single pitch deviation fp = max_j |PITCH_j|;
- cumulative pitch deviation Fp = range of the running sum of the single
  pitch deviations, starting from 0 before space 02 (a rack does not close
  on itself as a gear does, so the sum does not return to 0);
- helix slope deviation fHβ = face width · tan(β_measured − β_nominal) per
  flank and space; the rack's value is max_j |fHβ_j| per flank;
- profile slope deviation fHα = L_α · tan(α_measured − α_nominal) per flank
  and space, L_α the profile evaluation length (below); max_j |fHα_j| per flank.

Functions broadcast over leading axes (racks), tooth spaces on the last axis.
A missing CMM value (NaN) makes the rack's value NaN: a maximum over the
spaces that were measured would flatter the rack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from rackqc.domain.product import Product
from rackqc.physics.analytical import stack_racks
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.quality.settings import quality_settings

_UM_PER_MM = 1000.0

#: ISO 53:1998 basic rack: addendum h_aP = 1.0 m, bottom clearance c_P = 0.25 m.
BASIC_RACK_ADDENDUM = 1.0
BASIC_RACK_CLEARANCE = 0.25


@dataclass(frozen=True, eq=False)
class RackDeviations:
    """ISO 1328-1 flank deviations of one rack (scalars) or many (arrays (n_racks,)), µm.

    The rack values are magnitudes (max over spaces of |·|); the per-space
    arrays (..., n_spaces) keep the sign: positive where the measured angle
    is larger than the drawing's. NaN where a CMM value the quantity needs is missing.
    """

    single_pitch_um: np.ndarray
    cumulative_pitch_um: np.ndarray
    helix_slope_l_um: np.ndarray
    helix_slope_r_um: np.ndarray
    profile_slope_l_um: np.ndarray
    profile_slope_r_um: np.ndarray
    helix_slope_l_per_space_um: np.ndarray
    helix_slope_r_per_space_um: np.ndarray
    profile_slope_l_per_space_um: np.ndarray
    profile_slope_r_per_space_um: np.ndarray
    helix_evaluation_length_mm: float
    profile_evaluation_length_mm: float

    @property
    def helix_slope_um(self) -> np.ndarray:
        """fHβ of the rack, the worse flank, µm."""
        return np.maximum(self.helix_slope_l_um, self.helix_slope_r_um)

    @property
    def profile_slope_um(self) -> np.ndarray:
        """fHα of the rack, the worse flank, µm."""
        return np.maximum(self.profile_slope_l_um, self.profile_slope_r_um)


def single_pitch_deviation_um(pitch_um):
    """fp, µm: the largest |single pitch deviation| over the spaces (last axis)."""
    return np.max(np.abs(np.asarray(pitch_um, dtype=float)), axis=-1)


def cumulative_pitch_deviation_um(pitch_um):
    """Fp, µm: max − min of the running sum of the pitch deviations, 0 included.

    pitch_um: single pitch deviations per space, µm, (..., n_spaces); element 0
    (space 01, no predecessor) is ignored and the sum starts at 0 there.
    """
    pitch = np.asarray(pitch_um, dtype=float)[..., 1:]
    running = np.cumsum(pitch, axis=-1)
    zero = np.zeros(running.shape[:-1] + (1,))
    running = np.concatenate([zero, running], axis=-1)
    return np.max(running, axis=-1) - np.min(running, axis=-1)


def helix_slope_deviation_um(helix_deg, helix_nominal_deg, face_width_mm):
    """fHβ per flank trace, µm, signed: face width · tan(β − β_nominal)."""
    return _slope_um(face_width_mm, helix_deg, helix_nominal_deg)


def profile_slope_deviation_um(pressure_angle_deg, pressure_angle_nominal_deg, evaluation_length_mm):
    """fHα per profile trace, µm, signed: L_α · tan(α − α_nominal)."""
    return _slope_um(evaluation_length_mm, pressure_angle_deg, pressure_angle_nominal_deg)


def _slope_um(length_mm, measured_deg, nominal_deg):
    # A straight trace tilted by the angle error moves its far end, relative
    # to its near end, by length · tan(error) across the design trace.
    error_rad = np.radians(np.asarray(measured_deg, dtype=float) - nominal_deg)
    return length_mm * np.tan(error_rad) * _UM_PER_MM


def active_flank_length_mm(dedendum_mm: float, normal_module_mm: float, pressure_angle_deg: float) -> float:
    """Length of the rack flank in mesh, measured along the flank in the normal section, mm.

    The working depth is the rack's addendum plus the part of its dedendum the
    pinion tip reaches, h_w = h_a + (h_f − c), with the ISO 53 basic-rack
    addendum h_a = 1.0 m_n and clearance c = 0.25 m_n (the product file gives
    only the dedendum); along a flank inclined at α_n that depth is h_w / cos α_n.
    """
    working_depth = BASIC_RACK_ADDENDUM * normal_module_mm + dedendum_mm - BASIC_RACK_CLEARANCE * normal_module_mm
    return working_depth / math.cos(math.radians(pressure_angle_deg))


def profile_evaluation_length_mm(product: Product) -> float:
    """L_α for fHα, mm: ``[quality] profile_evaluation_length_mm``, else the active flank length."""
    override = quality_settings(product).profile_evaluation_length_mm
    if override is not None:
        return override
    rack = product.rack
    return active_flank_length_mm(rack.dedendum_mm, rack.normal_module_mm, rack.normal_pressure_angle_deg)


def rack_deviations(product: Product, racks: RackGeometry | Sequence[RackGeometry]) -> RackDeviations:
    """fp, Fp, fHβ and fHα of one rack, or of many in one vectorised pass.

    racks: one RackGeometry (fields (n_spaces,) -> scalar results, or already
    stacked (n_racks, n_spaces)), or a list of them (-> arrays (n_racks,)).
    """
    rack = racks if isinstance(racks, RackGeometry) else stack_racks(racks)
    design = product.rack
    l_alpha = profile_evaluation_length_mm(product)
    per_space = {
        "helix_slope_l": helix_slope_deviation_um(rack.helix_l_deg, design.helix_angle_deg, design.face_width_mm),
        "helix_slope_r": helix_slope_deviation_um(rack.helix_r_deg, design.helix_angle_deg, design.face_width_mm),
        "profile_slope_l": profile_slope_deviation_um(rack.press_l_deg, design.normal_pressure_angle_deg, l_alpha),
        "profile_slope_r": profile_slope_deviation_um(rack.press_r_deg, design.normal_pressure_angle_deg, l_alpha),
    }
    worst = {f"{name}_um": np.max(np.abs(values), axis=-1) for name, values in per_space.items()}
    return RackDeviations(
        single_pitch_um=single_pitch_deviation_um(rack.pitch_um),
        cumulative_pitch_um=cumulative_pitch_deviation_um(rack.pitch_um),
        **worst,
        **{f"{name}_per_space_um": values for name, values in per_space.items()},
        helix_evaluation_length_mm=design.face_width_mm,
        profile_evaluation_length_mm=l_alpha,
    )
