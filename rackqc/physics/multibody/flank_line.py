"""A flank's contact integrated along its face width by pieces, without sampling the face
(docs/models.md, "Multibody model", "Contact").

Across the face width x a pinion flank meets its rack plane where its profile line at x
is deepest (pinion_surface.contact_roll). That roll parameter moves linearly with x,
u*(x) = u*(0) - σ x tan β / r_p, so the face splits at the x where u* reaches the form
and tip circles into three pieces, each with a penetration δ(x) in closed form:

- the active profile: the involute helicoid is ruled, its tangency with a plane is a
  straight line, so δ is linear in x;
- the tip edge (u* past the tip) and the form edge (u* below the form circle's u_f):
  δ is that edge helix's distance from the plane, a sinusoid in x plus a linear term,
  concave while the edge turns away from the plane, which the form edge does down to
  u* = u_f - atan u_f (where its radius lies parallel to the plane, so that it moves
  along the plane's normal; 0.002 for RP7-M20, and the edge lies 16 µm behind its
  corner by then).

δ is linear or concave on each piece, so δ > 0 is one interval there; δ and its slope
are continuous at the joins (the deepest point is an envelope), so the intervals of
neighbouring pieces meet. Their ends are found by bracketed Newton steps and the
contact's force, moment and stiffness integrated over each by Gauss-Legendre. The linear
piece is integrated exactly by two nodes (every integrand is a polynomial of degree
two there), the edges to rounding by a few more. Sampling the face instead (strips at
midpoints) misplaces the end of a loaded patch by up to half a strip: in a stiff mesh,
where a patch is a millimetre long, that moved the rocking of a rack on a raised space
by 10-56 % between 64 and 128 strips (docs/models.md).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache

import numpy as np

from rackqc.physics.multibody.contact import REACH_ROLL, section_contact
from rackqc.physics.multibody.pinion_surface import PinionFlanks, contact_roll

#: Bracketed Newton steps for the ends of a loaded interval and an edge's top, at most, and
#: the step below which they stop: they start from a second-order guess and converge
#: quadratically, and an end's error enters the integrals only squared (δ vanishes there).
ROOT_STEPS = 12
ROOT_TOLERANCE_MM = 1e-9


@dataclass(frozen=True, eq=False)
class FlankPose:
    """Flanks against their rolled rack planes at the rack's pose, arrays of one shape (n,).

    normal_x/y/z: the rolled plane normal; offset: n·P (mm); chi_at_centre: the tooth section
    angle at x = 0 with the pinion angle in (rad); side σ; shift_mm s, yoke_mm w.
    """

    normal_x: np.ndarray
    normal_y: np.ndarray
    normal_z: np.ndarray
    offset: np.ndarray
    chi_at_centre: np.ndarray
    side: np.ndarray
    shift_mm: np.ndarray
    yoke_mm: np.ndarray

    def take(self, index) -> "FlankPose":
        """The flanks at ``index`` (an index array into the flat arrays)."""
        return FlankPose(*(getattr(self, f.name)[index] for f in fields(self)))

    def at(self, flanks: PinionFlanks, x_mm):
        """δ (mm), dδ/dx, d²δ/dx² (1/mm), the contact point (y, z) and the tangency's unclamped
        roll parameter u* at stations x (n, ...)."""
        extra = (1,) * (np.ndim(x_mm) - self.side.ndim)
        nx, ny, nz, side, chi0, offset, shift, yoke = (
            a.reshape(a.shape + extra) if extra else a
            for a in (self.normal_x, self.normal_y, self.normal_z, self.side, self.chi_at_centre, self.offset,
                      self.shift_mm, self.yoke_mm))
        lead = flanks.lead_rad_per_mm
        delta, y, z, u = section_contact(flanks, nx, ny, nz, offset, x_mm, chi0 + lead * x_mm, side, shift, yoke)
        # The section turns by lead per mm: ∂(y, z)/∂χ = (z, -y) at a fixed profile point,
        # which is the whole slope at the deepest point (∂δ/∂u = 0 there, or u is clamped).
        slope = -nx - lead * (ny * z - nz * y)
        on_edge = (u < flanks.roll_min) | (u > flanks.roll_max)
        curvature = np.where(on_edge, lead ** 2 * (ny * y + nz * z), 0.0)
        return delta, slope, curvature, y, z, u


def face_pieces(flanks: PinionFlanks, pose: FlankPose) -> np.ndarray:
    """The face-width intervals (n, 3, 2) of each flank's form edge, active profile and tip edge, mm.

    Clipped to the face; an empty piece has both ends equal. The form edge ends where it
    stops turning away from the plane (PinionFlanks.form_edge_end_roll, within
    contact.section_contact's reach); the tip edge at REACH_ROLL past the tip.
    """
    u_centre = contact_roll(pose.normal_y, pose.normal_z, pose.chi_at_centre, pose.side, flanks.base_angle_rad)
    u_bounds = np.array([flanks.form_edge_end_roll, flanks.roll_min, flanks.roll_max,
                         flanks.roll_max + REACH_ROLL])
    # A spur pinion (no lead): ±inf, so the piece holding u* takes the whole face.
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.nan_to_num((u_centre[:, None] - u_bounds) / (pose.side[:, None] * flanks.lead_rad_per_mm),
                          nan=0.0, posinf=np.inf, neginf=-np.inf)                         # (n, 4)
    lo, hi = np.minimum(x[:, :-1], x[:, 1:]), np.maximum(x[:, :-1], x[:, 1:])
    half = 0.5 * flanks.face_width_mm
    lo = np.clip(lo, -half, half)
    return np.stack([lo, np.clip(hi, lo, half)], axis=-1)


def loaded_intervals(flanks: PinionFlanks, pose: FlankPose, pieces: np.ndarray) -> np.ndarray:
    """Where δ > 0 on each piece (n, 3, 2), mm; both ends equal where nowhere.

    δ is concave on every piece, so its top is one point (the end it rises toward, or
    where dδ/dx = 0) and δ > 0 one interval about it. The tangents at a piece's ends
    bound δ from above, which settles most pieces (far from their plane) unsearched;
    each search starts where the second-order expansion of δ about a known point puts
    its answer.
    """
    shape = pieces.shape[:-1]
    start, stop = pieces[..., 0].ravel(), pieces[..., 1].ravel()
    # A third of the pieces lie off the face (both ends clipped together): they carry nothing,
    # and leaving them out of the search saves a fifth of a run.
    some = np.flatnonzero(stop > start)
    lo, hi = start[some], stop[some]
    flat = pose.take(np.repeat(np.arange(shape[0]), shape[1])[some])
    d_lo, g_lo, c_lo, *_ = flat.at(flanks, lo)
    d_hi, g_hi, *_ = flat.at(flanks, hi)
    rising, falling = g_lo > 0.0, g_hi < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        meet = np.clip((d_hi - d_lo + g_lo * lo - g_hi * hi) / (g_lo - g_hi), lo, hi)
    bound = np.where(rising & falling, d_lo + g_lo * (meet - lo), np.where(rising, d_hi, d_lo))
    top = np.where(rising, hi, lo)
    inner = np.flatnonzero((bound > 0.0) & rising & falling)
    if inner.size:
        part = flat.take(inner)
        with np.errstate(divide="ignore", invalid="ignore"):
            guess = np.clip(lo[inner] - g_lo[inner] / c_lo[inner], lo[inner], hi[inner])
        top[inner] = _bracketed_root(lambda x: part.at(flanks, x)[1:3], lo[inner], hi[inner], True, guess)
    left, right = top.copy(), top.copy()
    maybe = np.flatnonzero(bound > 0.0)
    part = flat.take(maybe)
    d_top, g_top, c_top, *_ = part.at(flanks, top[maybe])
    loaded = d_top > 0.0
    for ends, sign, end_depth in ((left, -1.0, d_lo), (right, 1.0, d_hi)):
        end = (lo if sign < 0 else hi)[maybe]
        ends[maybe[loaded]] = end[loaded]
        search = loaded & (end_depth[maybe] < 0.0)
        if not search.any():
            continue
        k = maybe[search]
        d, g, c = d_top[search], sign * g_top[search], c_top[search]
        # The root of d + g t + c t² / 2 at t > 0 (c <= 0), in its stable form.
        with np.errstate(divide="ignore", invalid="ignore"):
            step = 2.0 * d / (np.sqrt(g * g - 2.0 * c * d) - g)
        outer = end[search]
        guess = np.clip(np.nan_to_num(top[k] + sign * step, nan=outer, posinf=outer, neginf=outer),
                        np.minimum(top[k], outer), np.maximum(top[k], outer))
        sub = flat.take(k)
        bracket = (outer, top[k]) if sign < 0 else (top[k], outer)
        ends[k] = _bracketed_root(lambda x, sub=sub: sub.at(flanks, x)[0:2], *bracket, sign > 0, guess)
    intervals = np.stack([start, start], axis=-1)
    intervals[some] = np.stack([left, right], axis=-1)
    return intervals.reshape(shape + (2,))


def gauss_nodes(intervals: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre stations and weights (mm) of ``order`` nodes on each interval (..., 2),
    shaped (..., order)."""
    xi, wi = legendre(order)
    mid = 0.5 * (intervals[..., 0] + intervals[..., 1])
    half = 0.5 * (intervals[..., 1] - intervals[..., 0])
    return mid[..., None] + half[..., None] * xi, half[..., None] * wi


@lru_cache(maxsize=None)
def legendre(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1], computed once per order (6 ms each)."""
    return np.polynomial.legendre.leggauss(order)


def _bracketed_root(f, lo, hi, positive_at_lo, start):
    """Root of f in [lo, hi] where it changes sign (f(lo) > 0 where ``positive_at_lo``).

    f(x) returns (value, derivative). Newton steps from ``start``, kept inside the
    shrinking bracket by bisection, until every step is below ROOT_TOLERANCE_MM or
    after ROOT_STEPS.
    """
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    x = np.array(start, dtype=float)
    for _ in range(ROOT_STEPS):
        value, derivative = f(x)
        # The bracket keeps the sign f has at lo on its lo side.
        move_lo = (value > 0.0) == positive_at_lo
        lo, hi = np.where(move_lo, x, lo), np.where(move_lo, hi, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = x - value / derivative
        new = np.where((step >= lo) & (step <= hi), step, 0.5 * (lo + hi))
        done = np.all(np.abs(new - x) < ROOT_TOLERANCE_MM)
        x = new
        if done:
            break
    return x
