"""The contact balance and Newton compiled: flank_line's integration along the face,
equilibrium's sums and solver.newton's iteration (docs/models.md, "Cost").

What Newton asks at every iteration, the residual ∂U/∂q, the stiffness matrix and the
potential U at many positions at once, is equilibrium.contact_state + balance +
MultibodyModel._potential. In numpy those evaluate every flank's three face pieces in
some thirty passes over temporaries of ~27,000 elements, each pass a numpy call; here each
flank is taken once, its pieces, loaded intervals and Gauss sums computed in registers
(:func:`_flank_into`). It is the same mathematics, step by step, as flank_line.loaded_intervals
(concave δ on each piece, the tangent bound, bracketed Newton from the second-order guess), and
the involute and its tangency are pinion_surface's own functions compiled; the numpy path
stays the reference (tests/physics/test_multibody_solver.py holds the two together).

:func:`balance_kernel` is that evaluation for Newton in Python (solver.newton); :func:`newton_kernel`
runs Newton itself, with its line search, position by position, and keeps the flank forces and
the drive load of the last evaluation, the state at the solution, which numpy's contact_state
computed once more per pass: together 40 % of a run (docs/performance.md, "Multibody model").

Compiled on first use with ``cache=True``: the first process on a machine pays numba's
compile (its first run 4.2 s CPU with the imports), every later one loads it from the
cache (1.3 s; docs/models.md, "Cost").
"""

from __future__ import annotations

import math

import numba
import numpy as np
# numba's own LAPACK entry (what its np.linalg.solve calls, scipy's dgesv): called on buffers
# made once, a solve costs 0.18 µs instead of 0.57 µs and compiles in 0.7 s instead of 4.5 s.
# Private to numba (numba.np.linalg since 0.49); a numba without it fails at this import.
from numba.np.linalg import F_INT_nptype, _LAPACK, ensure_lapack

from rackqc.physics.multibody.contact import REACH_ROLL
from rackqc.physics.multibody.flank_line import ROOT_STEPS, ROOT_TOLERANCE_MM
from rackqc.physics.multibody.pinion_surface import PinionFlanks, involute_point, normal_angle, roll_of_normal_angle

_jit = numba.njit(cache=True, error_model="numpy", fastmath=False)
_involute_point = _jit(involute_point)
_normal_angle = _jit(normal_angle)
ensure_lapack()
_xgesv = _LAPACK().numba_xgesv(numba.float64)
_DOUBLE = ord("d")          # LAPACK's kind; ord() inside the kernel would compile numba's unicode support
_roll_of_normal_angle = _jit(roll_of_normal_angle)


def geometry(flanks: PinionFlanks) -> np.ndarray:
    """The pinion's scalars the kernel needs, in the order :func:`_at` reads them."""
    return np.array([flanks.base_radius_mm, flanks.centre_z_mm, flanks.base_angle_rad, flanks.roll_min,
                     flanks.roll_max, flanks.lead_rad_per_mm, flanks.face_width_mm, flanks.form_edge_end_roll,
                     REACH_ROLL])


@_jit
def _at(g, nx, ny, nz, omega_n, offset, chi0, side, shift, yoke, x):
    """flank_line.FlankPose.at at one station x: δ, dδ/dx, d²δ/dx², contact point y, z.
    omega_n: the flank's pinion_surface.normal_angle, the same at every station."""
    r_b, z_c, omega_b, u_min, u_max, lead = g[0], g[1], g[2], g[3], g[4], g[5]
    chi = chi0 + lead * x
    tangency = _roll_of_normal_angle(omega_n, chi, side, omega_b)
    roll = min(max(tangency, u_min), u_max)
    y, z = _involute_point(roll, chi, side, r_b, omega_b)
    delta = offset - (nx * x + ny * (y + shift) + nz * (z + z_c + yoke))
    slope = -nx - lead * (ny * z - nz * y)
    curvature = lead * lead * (ny * y + nz * z) if (tangency < u_min or tangency > u_max) else 0.0
    return delta, slope, curvature, y, z


@_jit
def _root(g, nx, ny, nz, omega_n, offset, chi0, side, shift, yoke, lo, hi, positive_at_lo, start, of_slope):
    """flank_line._bracketed_root at one piece: the root of δ (or of dδ/dx if ``of_slope``) in
    [lo, hi], Newton steps from ``start`` kept in the bracket by bisection."""
    x = start
    for _ in range(ROOT_STEPS):
        d, s, c, _, _ = _at(g, nx, ny, nz, omega_n, offset, chi0, side, shift, yoke, x)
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
def _end(g, nx, ny, nz, omega_n, offset, chi0, side, shift, yoke, top, d, g_top, c, outer, sign):
    """One end of a loaded interval beyond its top (flank_line.loaded_intervals, the ends)."""
    slope = sign * g_top
    step = 2.0 * d / (math.sqrt(slope * slope - 2.0 * c * d) - slope)
    guess = top + sign * step
    if not math.isfinite(guess):
        guess = outer
    guess = min(max(guess, min(top, outer)), max(top, outer))
    lo, hi = (outer, top) if sign < 0 else (top, outer)
    return _root(g, nx, ny, nz, omega_n, offset, chi0, side, shift, yoke, lo, hi, sign > 0, guess, False)


@_jit
def _flank_into(g, bounds, edges, grad, nx0, ny, nz0, off, chi_off, sd, stiffness, w, phi, theta, shift, free,
                exponent, xi, wi, residual, jacobian, energy, p, forces, at_flank, driven, drive):
    """One flank's balance added to residual[p], jacobian[p] and energy[p]; its force to
    forces[at_flank] and force · ∂δ/∂q[driven] to drive[p] (equilibrium.flank_forces and the drive
    load of MultibodyModel._solved). Node by node into the sums, in the order balance_kernel has always
    summed them, so that Newton sees the same balances to the last bit."""
    k = free.size
    half_face = 0.5 * g[6]
    lead = g[5]
    cos_phi, sin_phi = math.cos(phi), math.sin(phi)
    nx = nx0 * cos_phi + nz0 * sin_phi          # contact.rolled_normal
    nz = nz0 * cos_phi - nx0 * sin_phi
    chi0 = theta + chi_off
    # flank_line.face_pieces: where u* crosses the form-edge end, form, tip and reach.
    omega_n = _normal_angle(ny, nz, sd)                       # once a flank: its ~10 stations share it
    u_centre = _roll_of_normal_angle(omega_n, chi0, sd, g[2])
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
        d_lo, g_lo, c_lo, _, _ = _at(g, nx, ny, nz, omega_n, off, chi0, sd, shift, w, lo)
        d_hi, g_hi, _, _, _ = _at(g, nx, ny, nz, omega_n, off, chi0, sd, shift, w, hi)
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
            top = _root(g, nx, ny, nz, omega_n, off, chi0, sd, shift, w, lo, hi, True, guess, True)
        d_top, g_top, c_top, _, _ = _at(g, nx, ny, nz, omega_n, off, chi0, sd, shift, w, top)
        if not d_top > 0.0:
            continue
        left = lo if not d_lo < 0.0 else _end(g, nx, ny, nz, omega_n, off, chi0, sd, shift, w, top, d_top, g_top,
                                             c_top, lo, -1.0)
        right = hi if not d_hi < 0.0 else _end(g, nx, ny, nz, omega_n, off, chi0, sd, shift, w, top, d_top, g_top,
                                              c_top, hi, 1.0)
        if not right > left:
            continue
        # equilibrium.contact_state and balance: Gauss nodes on [left, right].
        mid, half = 0.5 * (left + right), 0.5 * (right - left)
        for n in range(xi.size):
            x = mid + half * xi[n]
            delta, _, _, y, z = _at(g, nx, ny, nz, omega_n, off, chi0, sd, shift, w, x)
            if not delta > 0.0:
                continue
            scale = stiffness * half * wi[n]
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
            forces[at_flank] += force
            drive[p] += force * grad[driven]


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
    bounds, edges, grad = _bounds(g), np.empty(4), np.empty(4)
    forces, drive = np.zeros(1), np.zeros(m)          # not asked for here
    for i in range(row.size):
        p = slot[row[i]]
        if p < 0:
            continue
        _flank_into(g, bounds, edges, grad, normal_x[i], normal_y[i], normal_z[i], offset[i], chi_offset[i],
                    side[i], stiffness[i], pose[p, 0], pose[p, 1], pose[p, 2], pose[p, 3], free, exponent, xi,
                    wi, residual, jacobian, energy, p, forces, 0, 0, drive)
    for p in range(m):
        _spring_into(residual, jacobian, energy, p, pose[p, 0], preload_N, rate_N_per_mm)
    return residual, jacobian, energy


@_jit
def _bounds(g):
    """The roll parameters where a flank's face pieces meet (flank_line.face_pieces): the form
    edge's end, the form and tip circles, the reach past the tip."""
    return np.array([g[7], g[3], g[4], g[4] + g[8]])


@_jit
def _spring_into(residual, jacobian, energy, p, w, preload_N, rate_N_per_mm):
    """The preloaded yoke spring's part of the balance at position p (yoke travel w, mm)."""
    residual[p, 0] += preload_N + rate_N_per_mm * w
    jacobian[p, 0, 0] += rate_N_per_mm
    energy[p] += preload_N * w + 0.5 * rate_N_per_mm * w * w


@_jit
def newton_kernel(g, first, normal_x, normal_y, normal_z, offset, chi_offset, side, stiffness, flank, start, free,
                  driven, exponent, xi, wi, preload_N, rate_N_per_mm, residual_scale, step_cap, tolerance,
                  max_iterations, n_flanks, armijo, halvings, search_from):
    """solver.newton on every position, compiled, with the balances of :func:`balance_kernel` and
    the state at each solution.

    The flanks of position p are first[p]:first[p + 1] (ContactSet's rows are sorted). Position
    by position it is the same iteration as the batched solver.newton and _descend (whose rows
    share nothing), step for step in the same arithmetic, the k×k solve by the same LAPACK
    routine as numpy's, so the iterates are the same; it saves the Python around them
    (docs/performance.md, "Multibody model"). armijo, halvings, search_from: solver's ARMIJO,
    HALVINGS and SEARCH_FROM, read by the caller at each call.

    Returns the poses (n, 4), the residual (n, k), Newton iterations (n,), convergence (n,), the
    normal force on each pinion flank (n, n_flanks) and Σ f ∂δ/∂q[driven] (n,) and the potential
    U (n,) at the solution.
    """
    n, k = start.shape[0], free.size
    pose_out = np.empty((n, 4))
    residual_out = np.zeros((n, k))
    iterations = np.zeros(n, dtype=np.int64)
    converged = np.zeros(n, dtype=np.bool_)
    forces_out = np.zeros((n, n_flanks))
    drive_out = np.zeros(n)
    energy_out = np.zeros(n)
    bounds, edges, grad = _bounds(g), np.empty(4), np.empty(4)
    # The state at the accepted iterate (r, jac, energy, its forces and drive) and at a trial step.
    r, jac, energy = np.zeros((1, k)), np.zeros((1, k, k)), np.zeros(1)
    forces, drive = np.zeros(n_flanks), np.zeros(1)
    tr, tj, te = np.zeros((1, k)), np.zeros((1, k, k)), np.zeros(1)
    t_forces, t_drive = np.zeros(n_flanks), np.zeros(1)
    pose, trial_pose = np.empty(4), np.empty(4)
    step, regular, pivots = np.empty(k), np.empty((k, k)), np.empty(k, dtype=F_INT_nptype)
    limit = np.empty(k)
    for a in range(k):
        limit[a] = tolerance * residual_scale[a]
    for p in range(n):
        lo, hi = first[p], first[p + 1]
        for c in range(4):
            pose[c] = trial_pose[c] = start[p, c]
        count, halving, done = 0, -1, False           # halving -1: the start's own evaluation
        slope = size = factor = 0.0
        search = False
        # One evaluation site (a second, inlined, would double numba's compile): each pass evaluates
        # trial_pose, then either halves the step again or accepts it and takes the next Newton step.
        while True:
            _position_into(g, bounds, edges, grad, lo, hi, normal_x, normal_y, normal_z, offset, chi_offset, side,
                           stiffness, flank, trial_pose, free, exponent, xi, wi, preload_N, rate_N_per_mm, driven,
                           tr, tj, te, t_forces, t_drive)
            if halving >= 0:
                # solver._descend: Armijo on the potential, or the residual halved, or the last halving.
                worst_trial = 0.0
                for a in range(k):
                    worst_trial = max(worst_trial, abs(tr[0, a]) / residual_scale[a])
                rounding = 1e-12 * (abs(energy[0]) + 1.0)
                if not ((te[0] <= energy[0] + armijo * factor * slope + rounding) or (worst_trial < 0.5 * size)
                        or halving == halvings or not search):
                    halving += 1
                    factor = _trial_into(trial_pose, pose, step, free, halving)
                    continue
                count += 1
            _accept(pose, r, jac, energy, forces, drive, trial_pose, tr, tj, te, t_forces, t_drive)
            done = True
            for a in range(k):
                done = done and abs(r[0, a]) < limit[a]
            if done or count >= max_iterations:
                break
            slope, size = _capped_step_into(step, r, jac, regular, pivots, step_cap, residual_scale)
            search = count >= search_from
            halving = 0
            factor = _trial_into(trial_pose, pose, step, free, halving)
        for c in range(4):
            pose_out[p, c] = pose[c]
        for a in range(k):
            residual_out[p, a] = r[0, a]
        for f in range(n_flanks):
            forces_out[p, f] = forces[f]
        iterations[p] = count
        converged[p] = done
        drive_out[p] = drive[0]
        energy_out[p] = energy[0]
    return pose_out, residual_out, iterations, converged, forces_out, drive_out, energy_out


@_jit
def _position_into(g, bounds, edges, grad, lo, hi, normal_x, normal_y, normal_z, offset, chi_offset, side,
                   stiffness, flank, pose, free, exponent, xi, wi, preload_N, rate_N_per_mm, driven,
                   residual, jacobian, energy, forces, drive):
    """The balance, potential, flank forces and drive sum of one position at ``pose`` (4,), from
    its flanks lo:hi, into the (cleared) arrays of one row."""
    # Element by element, here and in _accept: numba compiles an array-slice assignment per array
    # type, seconds of a cold start for nothing the loops do not do.
    for a in range(residual.shape[1]):
        residual[0, a] = 0.0
        for c in range(residual.shape[1]):
            jacobian[0, a, c] = 0.0
    for f in range(forces.size):
        forces[f] = 0.0
    energy[0] = drive[0] = 0.0
    for i in range(lo, hi):
        _flank_into(g, bounds, edges, grad, normal_x[i], normal_y[i], normal_z[i], offset[i], chi_offset[i],
                    side[i], stiffness[i], pose[0], pose[1], pose[2], pose[3], free, exponent, xi, wi, residual,
                    jacobian, energy, 0, forces, flank[i], driven, drive)
    _spring_into(residual, jacobian, energy, 0, pose[0], preload_N, rate_N_per_mm)


@_jit
def _capped_step_into(step, r, jac, regular, pivots, step_cap, residual_scale):
    """solver.newton's step at one position into ``step`` (k,): Newton's, scaled down so that no
    |step| exceeds step_cap; returns the potential's slope along it and the scaled residual's
    largest term (solver._descend's slope and size)."""
    k = step.size
    # solver._solve: a diagonal 1e-12 of the largest keeps a contactless position solvable.
    largest = 0.0
    for a in range(k):
        largest = max(largest, abs(jac[0, a, a]))
    floor = 1e-12 * largest + 1e-300
    for a in range(k):
        step[a] = -r[0, a]
        for c in range(k):
            regular[c, a] = jac[0, a, c] + (floor if a == c else 0.0)         # LAPACK's column order
    if _xgesv(_DOUBLE, k, 1, regular.ctypes, k, pivots.ctypes, step.ctypes, k) != 0:
        for a in range(k):
            step[a] = np.nan               # singular or not finite: the position does not converge
    worst = 1.0                            # the cap: no |step| beyond step_cap
    for a in range(k):
        worst = max(worst, abs(step[a]) / step_cap[a])
    slope = 0.0
    size = 0.0
    for a in range(k):
        step[a] = step[a] / worst
        slope += r[0, a] * step[a]
        size = max(size, abs(r[0, a]) / residual_scale[a])
    return slope, size


@_jit
def _trial_into(trial_pose, pose, step, free, halving):
    """The pose ``step`` · 0.5^halving from ``pose`` in the free coordinates; returns that factor."""
    factor = 0.5 ** halving
    for c in range(4):
        trial_pose[c] = pose[c]
    for a in range(free.size):
        trial_pose[free[a]] = pose[free[a]] + step[a] * factor
    return factor


@_jit
def _accept(pose, r, jac, energy, forces, drive, trial_pose, tr, tj, te, t_forces, t_drive):
    """The trial's pose and state become the iterate's (one row each, as _position_into fills them)."""
    for c in range(4):
        pose[c] = trial_pose[c]
    for a in range(r.shape[1]):
        r[0, a] = tr[0, a]
        for c in range(r.shape[1]):
            jac[0, a, c] = tj[0, a, c]
    for f in range(forces.size):
        forces[f] = t_forces[f]
    energy[0] = te[0]
    drive[0] = t_drive[0]
