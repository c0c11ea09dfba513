"""The pinion's tooth flanks: involute helicoids about the pinion axis (docs/physics.md,
"Lightweight multibody model"; seed §4.1).

Frame (docs/formats.md): x along the pinion axis, y along the rack, z from the
rack axis to the pinion axis, which sits at the nominal centre distance
z_c = (BRTR + h_f - D_r/2) + r_p. In the transverse plane (x = const) a flank
is an involute of the base circle r_b; the plane at x shows the section at
x = 0 turned by x tan β / r_p (the helix). The pinion angle θ turns the
pinion about -x, so that θ grows with the rack position (s = r_p θ).

A point of a flank is named by its tooth section angle χ (the angle the
tooth's centre line is turned from -z toward -y), its side σ (+1 for the
flank facing +y, which meets the rack's R flanks; -1 for the one facing -y,
L) and its involute roll parameter u = ρ / r_b (ρ the profile's radius of
curvature, u = 0 on the base circle). The functions broadcast over any
array shape.

The contact of one profile line (one face-width station) with a plane is
solved in closed form (:func:`contact_roll`): sampling the profile instead
would leave the deepest sampled point up to h² / (8ρ) short of the true
tangency (0.4 µm at h = 0.1 mm, ρ = 3 mm), a jitter larger than the yoke
travel the seed's benchmark allows. :func:`flank_grid` gives the sampled
face width × profile points, against which the closed form is tested.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rackqc.domain.product import Product

#: Clearance between the pinion tip and the rack root, in modules (ISO 53 basic rack).
TIP_CLEARANCE_MODULES = 0.25


@dataclass(frozen=True)
class PinionFlanks:
    """Geometry of the pinion's flanks, mm and rad.

    teeth z; pitch_radius_mm r_p = z m_n / (2 cos β); base_radius_mm r_b =
    r_p cos α_t; centre_z_mm z_c (pinion axis above the rack axis, nominal
    centre distance); base_angle_rad ω_b, angle of a flank's base point from
    its tooth's centre line; roll_min, roll_max, the active profile as involute
    roll parameters u (pinion form circle to tip circle); lead_rad_per_mm
    tan β / r_p, the turn of the transverse section per mm of face width;
    face_width_mm b, the face centred on x = 0.
    """

    teeth: int
    pitch_radius_mm: float
    base_radius_mm: float
    centre_z_mm: float
    base_angle_rad: float
    roll_min: float
    roll_max: float
    lead_rad_per_mm: float
    face_width_mm: float

    @property
    def tooth_pitch_rad(self) -> float:
        return 2.0 * math.pi / self.teeth

    @property
    def form_edge_end_roll(self) -> float:
        """Roll parameter u* of a plane's tangency at which the form edge stops turning away from
        the plane, u_f - atan u_f: there the edge's radius lies parallel to the plane (flank_line)."""
        return self.roll_min - math.atan(self.roll_min)

    @property
    def transverse_tan_alpha(self) -> float:
        """tan α_t = sqrt(r_p² - r_b²) / r_b."""
        return math.sqrt(self.pitch_radius_mm ** 2 - self.base_radius_mm ** 2) / self.base_radius_mm


def transverse_pressure_angle_rad(normal_pressure_angle_deg, helix_angle_deg):
    """Transverse pressure angle α_t, rad: tan α_t = tan α_n / cos β."""
    return np.arctan(np.tan(np.radians(normal_pressure_angle_deg)) / np.cos(np.radians(helix_angle_deg)))


def pitch_line_z_mm(product: Product) -> float:
    """Height of the rack's pitch line above the rack axis, mm: BRTR + h_f - D_r/2 (seed eq. 3)."""
    r = product.rack
    return r.back_to_root_mm + r.dedendum_mm - r.diameter_mm / 2.0


def pinion_flanks(product: Product, tip_diameter_mm: float | None = None,
                  form_diameter_mm: float | None = None) -> PinionFlanks:
    """The pinion of ``product`` meshing with its rack.

    The pinion has the rack's normal module and pressure angle and the
    product's teeth and helix, no profile shift (the product gives none) and
    zero-backlash tooth thickness p_t / 2 on the pitch circle. The active
    profile, which the product file does not give either, is by default:
    tip diameter 2 (r_p + h_f - 0.25 m_n), the tip clearing the rack root by
    the ISO 53 clearance; form diameter where the involute starts, the
    undercut point that the generating rack (addendum h_f, the mating rack's
    dedendum) leaves on a pinion this small (:func:`undercut_roll`; 14.7 mm
    for RP7-M20, on a 14.4 mm base circle). The face width is the rack's (the
    contact can be no wider).
    """
    rack, pinion = product.rack, product.pinion
    if not math.isclose(pinion.helix_angle_deg, rack.helix_angle_deg, abs_tol=1e-9):
        raise ValueError(f"pinion helix {pinion.helix_angle_deg}° differs from the rack's "
                         f"{rack.helix_angle_deg}°: a crossed-axis mesh is not modelled "
                         "(the pinion axis is taken perpendicular to the rack axis)")
    m_n = rack.normal_module_mm
    beta = math.radians(pinion.helix_angle_deg)
    alpha_t = float(transverse_pressure_angle_rad(rack.normal_pressure_angle_deg, pinion.helix_angle_deg))
    r_p = pinion.teeth * m_n / (2.0 * math.cos(beta))
    r_b = r_p * math.cos(alpha_t)
    # Tooth half-thickness angle on the pitch circle, π / (2z), carried down
    # to the base circle by the involute function inv α = tan α - α.
    base_angle = math.pi / (2 * pinion.teeth) + math.tan(alpha_t) - alpha_t
    if tip_diameter_mm is None:
        tip_diameter_mm = 2.0 * (r_p + rack.dedendum_mm - TIP_CLEARANCE_MODULES * m_n)
    roll_max = _roll_at(tip_diameter_mm / 2.0, r_b)
    roll_min = (undercut_roll(r_p, r_b, base_angle, alpha_t, rack.dedendum_mm) if form_diameter_mm is None
                else _roll_at(form_diameter_mm / 2.0, r_b))
    if not 0.0 <= roll_min < roll_max:
        raise ValueError(f"form diameter ({2 * r_b * math.hypot(1, roll_min):.3f} mm) must lie between "
                         f"the base circle ({2 * r_b:.3f} mm) and the tip ({tip_diameter_mm:.3f} mm)")
    return PinionFlanks(
        teeth=pinion.teeth, pitch_radius_mm=r_p, base_radius_mm=r_b,
        centre_z_mm=pitch_line_z_mm(product) + r_p, base_angle_rad=base_angle,
        roll_min=roll_min, roll_max=roll_max,
        lead_rad_per_mm=math.tan(beta) / r_p, face_width_mm=rack.face_width_mm)


def _roll_at(radius_mm: float, base_radius_mm: float) -> float:
    """Involute roll parameter u at a radius: u = sqrt(r² - r_b²) / r_b (NaN inside the base circle)."""
    return math.sqrt(radius_mm ** 2 - base_radius_mm ** 2) / base_radius_mm if radius_mm >= base_radius_mm \
        else math.nan


def undercut_roll(pitch_radius_mm, base_radius_mm, base_angle_rad, alpha_t_rad, tool_addendum_mm) -> float:
    """Roll parameter where the involute of a generated pinion begins, rad.

    The generating rack's tip corner (sharp, ``tool_addendum_mm`` inside the
    pitch circle) rolls with the pitch circle and traces a trochoid; where
    the trochoid crosses the involute, the tool has cut the involute away
    below (undercut). Returns 0 when the trochoid stays inside the base
    circle (no undercut). Found by sampling the trochoid and refining the
    crossing by bisection.
    """
    r_p, r_b = pitch_radius_mm, base_radius_mm
    # Corner of the tool tooth next to the pinion tooth's +y flank, in the
    # pinion's frame at zero roll: a tool tooth narrows toward its tip.
    y0 = r_p * base_angle_rad - r_p * (math.tan(alpha_t_rad) - alpha_t_rad) + tool_addendum_mm * math.tan(alpha_t_rad)
    z0 = -r_p + tool_addendum_mm

    def gap(phi):
        # Tool moved by r_p φ while the pinion turned by φ, seen from the pinion.
        ty = y0 + r_p * phi
        y, z = ty * np.cos(phi) + z0 * np.sin(phi), -ty * np.sin(phi) + z0 * np.cos(phi)
        r = np.hypot(y, z)
        u = np.sqrt(np.maximum(r ** 2 - r_b ** 2, 0.0)) / r_b
        flank = base_angle_rad - (u - np.arctan(u))          # polar angle of the involute at r
        return np.arctan2(y, -z) - flank, r

    phi = np.linspace(-1.5, 1.5, 6001)
    g, r = gap(phi)
    outside = r > r_b * (1.0 + 1e-9)
    crossing = np.flatnonzero(outside[:-1] & outside[1:] & (np.sign(g[:-1]) != np.sign(g[1:])))
    if crossing.size == 0:
        return 0.0
    lo, hi = phi[crossing[-1]], phi[crossing[-1] + 1]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.sign(gap(mid)[0]) == np.sign(gap(lo)[0]) else (lo, mid)
    return _roll_at(float(gap(0.5 * (lo + hi))[1]), r_b)


def involute_point(roll, chi, side, base_radius_mm, base_angle_rad):
    """Point of a flank in the transverse plane relative to the pinion axis, mm (y, z).

    roll: involute roll parameter u (rad); chi: the tooth section's angle χ
    (rad); side: σ = +1 / -1 (flank facing +y / -y). The base point of the
    involute is at polar angle ω0 = σ (ω_b - u) - χ from -z (toward +y), and
    the point lies u r_b along the base circle's tangent from it:
    r_b (e(ω0) + σ u t(ω0)), e = (sin, -cos), t = (cos, sin).
    """
    omega = side * (base_angle_rad - roll) - chi
    c, s = np.cos(omega), np.sin(omega)
    su = side * roll
    return base_radius_mm * (s + su * c), base_radius_mm * (su * s - c)


def contact_roll(normal_y, normal_z, chi, side, base_angle_rad):
    """Roll parameter u* where a flank's transverse profile touches a plane (closed form).

    normal_y, normal_z: the transverse components of the plane's unit normal
    (pointing out of the rack material toward the pinion). An involute's
    normal at u is the base tangent t(ω0) and its outward normal σ t(ω0)
    must oppose the plane's: ω0* = atan2(-σ n_z, -σ n_y), and u* = ω_b -
    σ (ω0* + χ). Unclamped: u* outside the active profile means the contact
    has left it (the caller takes the profile's end instead). Along the
    profile the penetration has its one maximum at u* (the involute is
    convex), so this is the deepest point of the profile line.
    """
    return roll_of_normal_angle(normal_angle(normal_y, normal_z, side), chi, side, base_angle_rad)


def normal_angle(normal_y, normal_z, side):
    """ω0* of :func:`contact_roll`, the polar angle of the base point whose tangent opposes the
    plane's normal (rad): it depends on the plane and the side alone, not on the section angle χ,
    so a flank's searches along its face need it once (kernel.py)."""
    return np.arctan2(-side * normal_z, -side * normal_y)


def roll_of_normal_angle(omega, chi, side, base_angle_rad):
    """u* = ω_b - σ (ω0* + χ) of :func:`contact_roll` from ω0* (:func:`normal_angle`), rad."""
    return base_angle_rad - side * (omega + chi)


def flank_grid(flanks: PinionFlanks, theta_rad: float, tooth: int, side: int, n_profile: int, face_x_mm):
    """Sampled points of one flank on its involute helicoid, face width × profile, mm.

    Points of pinion tooth ``tooth`` (0 is centred on -z at θ = 0), side σ,
    at pinion angle θ, in the frame with the pinion axis at (y = 0, z = z_c):
    arrays x, y, z of shape (n_face, n_profile) at the face-width stations
    face_x_mm (n_face,), the profile sampled evenly in roll parameter over the
    active profile.
    """
    face_x_mm = np.asarray(face_x_mm, dtype=float)
    roll = np.linspace(flanks.roll_min, flanks.roll_max, n_profile)
    chi = theta_rad - tooth * flanks.tooth_pitch_rad + flanks.lead_rad_per_mm * face_x_mm
    y, z = involute_point(roll[None, :], chi[:, None], side, flanks.base_radius_mm, flanks.base_angle_rad)
    x = np.broadcast_to(face_x_mm[:, None], y.shape)
    return x, y, z + flanks.centre_z_mm
