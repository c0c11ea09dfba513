"""Compliant contact of the pinion flanks with the rack's flank planes
(seed §4.1: f_n = K δ^a; docs/physics.md, "Lightweight multibody model").

Poses, in the frame fixed to the housing with the pinion axis at
(y = 0, z = z_c): the rack is moved by -s along y (the space at y_j = s sits
under the pinion), by -w along z (w is the yoke travel: the rack moves away
from the pinion) and rolled by φ about its own axis (right-handed about +y).
A rack plane (n, n·P) then has the normal R_y(φ) n, and a pinion point p
lies δ = n·P - R_y(φ) n · (p + (0, s, w)) deep inside the rack material.

At each face-width station x the contact point is the deepest point of the
flank's profile line there (pinion_surface.contact_roll), so δ(x) is the
flank's penetration at x, and the flank carries the line load
(K_flank / b) δ(x)^a along its face width b, integrated by flank_line: a flank
pressed evenly along its whole face carries K_flank δ^a. K_flank is K per node
of facets of a given size (:func:`flank_stiffness`), or the seed's K itself read
as one node per flank.

Quasi-static and frictionless: the contact damping C of the seed's law
vanishes with δ̇ at the bench's 5-10 mm/s, and friction is applied to the
result (model.py). All functions broadcast over any array shape.
"""

from __future__ import annotations

import numpy as np

from rackqc.physics.multibody.pinion_surface import PinionFlanks, contact_roll, involute_point

#: Seed Table 2: rack-pinion contact stiffness, N/mm.
RACK_PINION_STIFFNESS_N_PER_MM = 3.45e6
#: A facet size (mm) for reading K per node, as RecurDyn applies it: the coarsest flat facet
#: that follows RP7-M20's involute at its pitch circle (radius of curvature 2.92 mm) within
#: 1 µm (chord height h²/8ρ). The seed's Table 3 leaves its facets blank; not the default
#: (docs/models.md, "Seed benchmark: the perfect rack").
CHORD_FACET_MM = 0.15
#: Past the tip by more than this roll parameter (rad) a tooth section is out
#: of reach: its tip has left the plane by 0.3 mm, and the infinite plane
#: must not catch teeth far from the mesh (flank_line ends the tip edge there).
REACH_ROLL = 0.3


def flank_stiffness(stiffness, face_width_mm, facet_size_mm=None):
    """K_flank of one flank pressed evenly along its whole face (N/mm^a): the seed's K itself
    (facet_size_mm None, one node per flank), or K per node times the nodes across the face,
    face width / facet size (seed §4.1-4.2)."""
    return stiffness if facet_size_mm is None else stiffness * face_width_mm / facet_size_mm


def rolled_normal(normal_x, normal_z, roll_rad=None, cos_sin=None):
    """x and z components of a rack normal after the rack rolls by φ about +y (rad).

    ``cos_sin`` may give (cos φ, sin φ) instead of φ, already spread to the normals' shape.
    """
    c, s = (np.cos(roll_rad), np.sin(roll_rad)) if cos_sin is None else cos_sin
    return normal_x * c + normal_z * s, normal_z * c - normal_x * s


def section_contact(flanks: PinionFlanks, normal_x, normal_y, normal_z, offset, x_mm, chi, side,
                    rack_shift_mm, yoke_travel_mm):
    """Penetration of a pinion flank's profile line at face-width stations into a rack plane, mm.

    normal_*: the (rolled) plane normal; offset: n·P of the plane in the rack
    frame (mm); x_mm: the station; chi: its tooth section angle (rad);
    side: σ; rack_shift_mm s and yoke_travel_mm w of the rack's pose.
    Returns δ (mm, > 0 inside the rack), the contact point (y, z) relative to
    the pinion axis (mm) and the tangency's roll parameter u* before it is
    clamped to the active profile (outside it, the contact is the tip or form
    edge; how far outside a contact is still real is flank_line's business).
    """
    tangency = contact_roll(normal_y, normal_z, chi, side, flanks.base_angle_rad)
    # Past either end of the active profile the deepest point is that end (tip or form circle).
    roll = np.clip(tangency, flanks.roll_min, flanks.roll_max)
    y, z = involute_point(roll, chi, side, flanks.base_radius_mm, flanks.base_angle_rad)
    delta = offset - (normal_x * x_mm + normal_y * (y + rack_shift_mm)
                      + normal_z * (z + flanks.centre_z_mm + yoke_travel_mm))
    return delta, y, z, tangency


def penetration_gradient(flanks: PinionFlanks, normal_x, normal_y, normal_z, x_mm, y, z, yoke_travel_mm):
    """∂δ/∂(w, φ, θ, s) of the penetration at a station's contact point, each like δ.

    w yoke travel (mm), φ rack roll (rad), θ pinion angle (rad), s rack
    position (mm). At the deepest point of the profile ∂δ/∂u = 0, so moving
    the contact along the profile adds nothing (and a clamped end does not
    move): the derivative at the fixed point is the whole derivative.
    (y, z): contact point relative to the pinion axis. The pinion turns about
    -x, so ∂p/∂θ = (0, z, -y); the roll turns R n by (n_z', 0, -n_x').
    """
    height = z + flanks.centre_z_mm + yoke_travel_mm         # above the rack axis
    d_w = -normal_z
    d_roll = normal_x * height - normal_z * x_mm
    d_theta = normal_z * y - normal_y * z
    d_s = -normal_y
    return d_w, d_roll, d_theta, d_s


def contact_force(delta, stiffness, exponent=1.0):
    """Normal force K δ^a of a compliant contact and its slope dF/dδ (seed §4.1).

    delta: penetration δ (mm, ≤ 0 is no contact); stiffness: K (N/mm^a) of
    the point; exponent a. Returns force (N) and slope (N/mm).
    """
    d = np.maximum(delta, 0.0)
    if exponent == 1.0:
        return stiffness * d, np.where(delta > 0.0, stiffness, 0.0)
    power = d ** (exponent - 1.0)
    return stiffness * power * d, exponent * stiffness * power
