"""The contact balance compiled: flank_line's integration along the face and equilibrium's
sums, one loop over the flanks (docs/models.md, "Cost").

What Newton asks at every iteration, the residual ∂U/∂q, the stiffness matrix and the
potential U at many positions at once, is equilibrium.contact_state + balance +
MultibodyModel._potential. In numpy those evaluate every flank's three face pieces in
some thirty passes over temporaries of ~27,000 elements, each pass a numpy call; here each
flank is taken once, its pieces, loaded intervals and Gauss sums computed in registers.
It is the same mathematics, step by step, as flank_line.loaded_intervals (concave δ on
each piece, the tangent bound, bracketed Newton from the second-order guess), and the
involute and its tangency are pinion_surface's own functions compiled; the numpy path
stays the reference (tests/physics/test_multibody_solver.py holds the two together) and
computes the forces per flank and the drive load once a run.

Compiled on first use with ``cache=True``: the first process on a machine pays numba's
compile (its first run 4.2 s CPU with the imports), every later one loads it from the
cache (1.3 s; docs/models.md, "Cost").
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rackqc.physics.multibody.contact import REACH_ROLL
from rackqc.physics.multibody.flank_line import ROOT_STEPS, ROOT_TOLERANCE_MM
from rackqc.physics.multibody.pinion_surface import PinionFlanks, contact_roll, involute_point

_jit = numba.njit(cache=True, error_model="numpy", fastmath=False)
_involute_point = _jit(involute_point)
_contact_roll = _jit(contact_roll)


def geometry(flanks: PinionFlanks) -> np.ndarray:
    """The pinion's scalars the kernel needs, in the order :func:`_at` reads them."""
    return np.array([flanks.base_radius_mm, flanks.centre_z_mm, flanks.base_angle_rad, flanks.roll_min,
                     flanks.roll_max, flanks.lead_rad_per_mm, flanks.face_width_mm, flanks.form_edge_end_roll,
                     REACH_ROLL])


@_jit
def _at(g, nx, ny, nz, offset, chi0, side, shift, yoke, x):
    """flank_line.FlankPose.at at one station x: δ, dδ/dx, d²δ/dx², contact point y, z."""
    r_b, z_c, omega_b, u_min, u_max, lead = g[0], g[1], g[2], g[3], g[4], g[5]
    chi = chi0 + lead * x
    tangency = _contact_roll(ny, nz, chi, side, omega_b)
    roll = min(max(tangency, u_min), u_max)
    y, z = _involute_point(roll, chi, side, r_b, omega_b)
    delta = offset - (nx * x + ny * (y + shift) + nz * (z + z_c + yoke))
    slope = -nx - lead * (ny * z - nz * y)
    curvature = lead * lead * (ny * y + nz * z) if (tangency < u_min or tangency > u_max) else 0.0
    return delta, slope, curvature, y, z


@_jit
def _root(g, nx, ny, nz, offset, chi0, side, shift, yoke, lo, hi, positive_at_lo, start, of_slope):
    """flank_line._bracketed_root at one piece: the root of δ (or of dδ/dx if ``of_slope``) in
    [lo, hi], Newton steps from ``start`` kept in the bracket by bisection."""
    x = start
    for _ in range(ROOT_STEPS):
        d, s, c, _, _ = _at(g, nx, ny, nz, offset, chi0, side, shift, yoke, x)
        value, derivative = (s, c) if of_slope else (d, s)
        if (value > 0.0) == positive_at_lo:
            lo = x
        else:
            hi = x
        step = x - value / derivative
        new = step if (step >= lo and step <= hi) else 0.5 * (lo + hi)
        done = abs(new - x) < ROOT_TOLERANCE_MM
        x = new
        if done:
            break
    return x


@_jit
def _end(g, nx, ny, nz, offset, chi0, side, shift, yoke, top, d, g_top, c, outer, sign):
    """One end of a loaded interval beyond its top (flank_line.loaded_intervals, the ends)."""
    slope = sign * g_top
    step = 2.0 * d / (math.sqrt(slope * slope - 2.0 * c * d) - slope)
    guess = top + sign * step
    if not math.isfinite(guess):
        guess = outer
    guess = min(max(guess, min(top, outer)), max(top, outer))
    lo, hi = (outer, top) if sign < 0 else (top, outer)
    return _root(g, nx, ny, nz, offset, chi0, side, shift, yoke, lo, hi, sign > 0, guess, False)


@_jit
def balance_kernel(g, row, normal_x, normal_y, normal_z, offset, chi_offset, side, stiffness,
                   slot, pose, free, exponent, xi, wi, preload_N, rate_N_per_mm):
    """Residual (m, k), stiffness matrix (m, k, k) and potential (m,) at the m positions
    whose ``slot`` (n_pos,) is >= 0; ``pose`` (m, 4) is (w, φ, θ, s) in slot order.

    Flanks as equilibrium.ContactSet (flat arrays, ``row`` their position), ``free`` the
    k free coordinates, ``xi``/``wi`` the Gauss-Legendre nodes and weights on [-1, 1].
    """
    m, k = pose.shape[0], free.size
    residual = np.zeros((m, k))
    jacobian = np.zeros((m, k, k))
    energy = np.zeros(m)
    half_face = 0.5 * g[6]
    lead = g[5]
    bounds = np.array([g[7], g[3], g[4], g[4] + g[8]])
    edges = np.empty(4)
    grad = np.empty(4)
    for i in range(row.size):
        p = slot[row[i]]
        if p < 0:
            continue
        w, phi, theta, shift = pose[p, 0], pose[p, 1], pose[p, 2], pose[p, 3]
        cos_phi, sin_phi = math.cos(phi), math.sin(phi)
        nx = normal_x[i] * cos_phi + normal_z[i] * sin_phi          # contact.rolled_normal
        nz = normal_z[i] * cos_phi - normal_x[i] * sin_phi
        ny, off, sd = normal_y[i], offset[i], side[i]
        chi0 = theta + chi_offset[i]
        # flank_line.face_pieces: where u* crosses the form-edge end, form, tip and reach.
        u_centre = _contact_roll(ny, nz, chi0, sd, g[2])
        for b in range(4):
            num, den = u_centre - bounds[b], sd * lead
            if den != 0.0:
                edges[b] = num / den
            else:
                edges[b] = math.inf if num > 0.0 else (-math.inf if num < 0.0 else 0.0)
        for piece in range(3):
            lo = min(max(min(edges[piece], edges[piece + 1]), -half_face), half_face)
            hi = min(max(max(edges[piece], edges[piece + 1]), lo), half_face)
            if not hi > lo:
                continue
            # flank_line.loaded_intervals on this piece.
            d_lo, g_lo, c_lo, _, _ = _at(g, nx, ny, nz, off, chi0, sd, shift, w, lo)
            d_hi, g_hi, _, _, _ = _at(g, nx, ny, nz, off, chi0, sd, shift, w, hi)
            rising, falling = g_lo > 0.0, g_hi < 0.0
            if rising and falling:
                meet = min(max((d_hi - d_lo + g_lo * lo - g_hi * hi) / (g_lo - g_hi), lo), hi)
                bound = d_lo + g_lo * (meet - lo)
            else:
                bound = d_hi if rising else d_lo
            if not bound > 0.0:
                continue
            top = hi if rising else lo
            if rising and falling:
                guess = lo - g_lo / c_lo
                guess = lo if math.isnan(guess) else min(max(guess, lo), hi)
                top = _root(g, nx, ny, nz, off, chi0, sd, shift, w, lo, hi, True, guess, True)
            d_top, g_top, c_top, _, _ = _at(g, nx, ny, nz, off, chi0, sd, shift, w, top)
            if not d_top > 0.0:
                continue
            left = lo if not d_lo < 0.0 else _end(g, nx, ny, nz, off, chi0, sd, shift, w, top, d_top, g_top,
                                                 c_top, lo, -1.0)
            right = hi if not d_hi < 0.0 else _end(g, nx, ny, nz, off, chi0, sd, shift, w, top, d_top, g_top,
                                                  c_top, hi, 1.0)
            if not right > left:
                continue
            # equilibrium.contact_state and balance: Gauss nodes on [left, right].
            mid, half = 0.5 * (left + right), 0.5 * (right - left)
            for n in range(xi.size):
                x = mid + half * xi[n]
                delta, _, _, y, z = _at(g, nx, ny, nz, off, chi0, sd, shift, w, x)
                if not delta > 0.0:
                    continue
                scale = stiffness[i] * half * wi[n]
                if exponent == 1.0:
                    force, rate = scale * delta, scale
                else:
                    power = delta ** (exponent - 1.0)
                    force, rate = scale * power * delta, exponent * scale * power
                # contact.penetration_gradient
                grad[0] = -nz
                grad[1] = nx * (z + g[1] + w) - nz * x
                grad[2] = nz * y - ny * z
                grad[3] = -ny
                for a in range(k):
                    ga = grad[free[a]]
                    residual[p, a] += force * ga
                    for c in range(k):
                        jacobian[p, a, c] += rate * ga * grad[free[c]]
                energy[p] += force * delta / (exponent + 1.0)
    for p in range(m):
        w = pose[p, 0]
        residual[p, 0] += preload_N + rate_N_per_mm * w
        jacobian[p, 0, 0] += rate_N_per_mm
        energy[p] += preload_N * w + 0.5 * rate_N_per_mm * w * w
    return residual, jacobian, energy
