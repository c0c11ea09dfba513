"""Rack roll and yaw from the flank angles of one tooth space (seed §5.1, eq. 12-15).

The pinion, seen as the cylinder T of seed eq. 4, touches both flanks of the
space it meshes with. When the two flanks are not parallel (different helix
angles) it can only touch both by rolling the rack about its axis by φ.
Angles in and out are in deg; the functions broadcast over any array shape
(tooth spaces, gear sets, ...).
"""

from __future__ import annotations

import numpy as np

#: Rack roll on the bench per unit of the rack body's rotation right-handed about +y
#: in a model that solves for it (the multibody model). docs/physics.md reads the seed's
#: φ (eq. 12-15) as the bench's rack roll, and every model reports roll in that reading.
#: The multibody rack body turns the other way from φ: seed eq. 4 turns the pinion's
#: cylinder T by φ in the rack frame, so φ is the pinion's roll relative to the rack
#: (docs/models.md, "Roll sign"). Should a real bench trace show the opposite sign to
#: the predictions, this reading is what to change, here and in physics.md, at once.
BENCH_ROLL_PER_BODY_ROLL = -1.0


def yaw_deg(helix_l_deg, helix_r_deg):
    """Yaw γ of the meshing pinion in a tooth space, deg (seed eq. 15).

    tan γ ≈ tan((β_R + β_L) / 2), i.e. γ is the mean helix angle of the L and R
    flank (deg).
    """
    return 0.5 * (np.asarray(helix_l_deg, dtype=float) + np.asarray(helix_r_deg, dtype=float))


def roll_exact(helix_l_deg, helix_r_deg, press_l_deg, press_r_deg):
    """Roll φ of the rack in a tooth space before the small-angle step, deg (seed eq. 12-14).

    φ = (tan β_L − tan β_R) / (tan α_L / cos β_L + tan α_R / cos β_R)

    with β the helix angles and α the normal pressure angles of the L / R flank
    (all in deg). Positive φ is right-handed about +y (seed eq. 4 rotates
    about y by +φ). "Exact" means before the small-error step of eq. 15;
    eq. 12-14 themselves already take φ small (seed eq. 8), which at the 0.1°
    a bench sees changes φ by ~1e-6 of itself.
    """
    beta_l, beta_r, alpha_l, alpha_r = (np.radians(np.asarray(a, dtype=float))
                                        for a in (helix_l_deg, helix_r_deg, press_l_deg, press_r_deg))
    phi = (np.tan(beta_l) - np.tan(beta_r)) / (np.tan(alpha_l) / np.cos(beta_l)
                                               + np.tan(alpha_r) / np.cos(beta_r))
    return np.degrees(phi)


def roll_approx(helix_l_deg, helix_r_deg, press_l_deg, press_r_deg, helix_ref_deg=None):
    """Roll φ of the rack in a tooth space, small-angle form, deg (seed eq. 15).

    φ ≈ −(β_R − β_L) / ((tan α_R + tan α_L) · cos β)

    β is the yaw γ of the same eq. 15, the mean helix (β_L + β_R) / 2 of the
    space, unless ``helix_ref_deg`` (e.g. the nominal helix) is given. The
    mean is the point eq. 12-14 are expanded about (the pinion meshes at yaw
    γ), so the second-order terms cancel and this form differs from
    :func:`roll_exact` only in third order of the flank errors; about the
    nominal helix the difference is second order (docs/models.md).
    """
    if helix_ref_deg is None:
        helix_ref_deg = yaw_deg(helix_l_deg, helix_r_deg)
    beta_l, beta_r, alpha_l, alpha_r, beta = (
        np.radians(np.asarray(a, dtype=float))
        for a in (helix_l_deg, helix_r_deg, press_l_deg, press_r_deg, helix_ref_deg))
    phi = -(beta_r - beta_l) / ((np.tan(alpha_r) + np.tan(alpha_l)) * np.cos(beta))
    return np.degrees(phi)
