"""The rack's flanks: one plane per flank of every tooth space, as the CMM measured it
(seed §5.1 eq. 1-3; docs/physics.md, "Lightweight multibody model").

Per space j and side (L faces -y, R faces +y, docs/formats.md), in the rack
frame (y along the rack from its centre, z from the rack axis to the pinion):

- normal, out of the rack material into the space (seed eq. 1-2):
  n = (-σ cos α sin β, -σ cos α cos β, sin α), σ = -1 for L, +1 for R, with
  the CMM's α (normal pressure angle) and β (helix) of that flank;
- point (seed eq. 3): P = (0, y_j + σ e_t/2, BRTR + h_f - D_r/2), on the
  pitch line at mid face width, e_t = p_t / 2 the transverse space width.

The deviations enter as eq. 16 reads them. The space centre y_j is the
CMM's axial position plus the accumulated single-pitch deviations (a pitch
deviation Δp_j moves space j and every space after it: the pinion, whose
pitch is perfect, feels it as the misfit |Δp_j| between the spaces j-1 and j
that it meshes with at once). The over-ball deviation ΔM_j lifts both
planes of the space by ΔM_j toward the pinion (eq. 16's pitch-line shift; a
lift of a V-groove is the same pair of planes as a narrower space). The
flank's helix and pressure angle turn its plane about P.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody.pinion_surface import pitch_line_z_mm

#: Sides in the order of every (..., 2) axis: L (σ = -1), R (σ = +1).
SIDES = np.array([-1.0, 1.0])
_MM_PER_UM = 1e-3


@dataclass(frozen=True, eq=False)
class FlankPlanes:
    """The flank planes of a rack in the rack frame, mm.

    normal (n_spaces, 2, 3): unit normals (x, y, z) of the L and R flank of
    each space, out of the rack material; offset (n_spaces, 2): n · P;
    centre_mm (n_spaces,): space centre y_j the planes were placed at
    (CMM position + accumulated pitch deviation); position_mm (n_spaces,):
    the CMM axial position, the bench's stroke coordinate; valid
    (n_spaces,): the space has every value the planes need.
    """

    normal: np.ndarray
    offset: np.ndarray
    centre_mm: np.ndarray
    position_mm: np.ndarray
    valid: np.ndarray


def flank_normal(helix_deg, press_deg, side):
    """Unit normal of a rack flank out of the rack material, (..., 3) (seed eq. 1-2).

    helix_deg β and press_deg α of the flank (deg), side σ (-1 L, +1 R):
    n = (-σ cos α sin β, -σ cos α cos β, sin α).
    """
    beta, alpha = np.radians(helix_deg), np.radians(press_deg)
    return np.stack([-side * np.cos(alpha) * np.sin(beta), -side * np.cos(alpha) * np.cos(beta),
                     np.sin(alpha) + 0.0 * side], axis=-1)


def accumulated_pitch_mm(pitch_um):
    """Axial shift of every space from its single-pitch deviations, mm, mean zero.

    The shift of space j is Δp_2 + ... + Δp_j (pitch_um[0], space 01, is 0);
    the mean is removed so the rack as a whole stays where the CMM put it
    (a common shift is only a pinion-angle offset).
    """
    shift = np.cumsum(np.nan_to_num(np.asarray(pitch_um, dtype=float)), axis=-1) * _MM_PER_UM
    return shift - shift.mean(axis=-1, keepdims=True)


def rack_flank_planes(product: Product, rack: RackGeometry) -> FlankPlanes:
    """The L and R flank plane of every tooth space of ``rack`` (seed eq. 1-3 with eq. 16's shifts)."""
    helix = np.stack([rack.helix_l_deg, rack.helix_r_deg], axis=-1)
    press = np.stack([rack.press_l_deg, rack.press_r_deg], axis=-1)
    normal = flank_normal(helix, press, SIDES)
    centre = np.asarray(rack.position_mm, dtype=float) + accumulated_pitch_mm(rack.pitch_um)
    half_space = product.transverse_pitch_mm / 4.0           # e_t / 2, e_t = p_t / 2
    point_y = centre[:, None] + SIDES * half_space
    point_z = pitch_line_z_mm(product) + np.asarray(rack.overball_dev_mm, dtype=float)[:, None]
    offset = normal[..., 1] * point_y + normal[..., 2] * point_z
    stacked = np.vstack([helix.T, press.T, [rack.position_mm, rack.pitch_um, rack.overball_dev_mm]])
    return FlankPlanes(normal, offset, centre, np.asarray(rack.position_mm, dtype=float),
                       np.isfinite(stacked).all(axis=0))
