"""Batched Newton iteration for many small independent equilibria at once.

Every rack position is its own 3-unknown problem (equilibrium.py); in
quasi-static frictionless equilibrium they share no state, so solving them
side by side is exact, and it lets numpy's per-call cost be paid once per
iteration for all positions instead of once per position (per-position
Newtons cost ~28x more, docs/performance.md). Positions leave the batch as
they converge.

The residual is the gradient of a potential that is convex in the
coordinates to first order in the rotations (contacts and spring,
equilibrium.py), but only piecewise smooth:
a step computed where a rack rocks on one small patch does not know the
contacts it is about to close, so a full step can overshoot into them, and
Newton then cycles between the two sides (seen on production racks in the
stiff mesh, 0.5 % of positions never converging). Each step is therefore capped
per coordinate and, after six plain steps, halved until the potential falls as its
gradient promises (Armijo) or the residual halves; after 12 halvings the last is
taken. That stops the cycling on production racks (tests/physics/test_multibody.py);
it is not a proof of convergence (the two escape clauses can let a step rise), and
what does not converge in max_iterations is reported so, NaN in the channels.

The multibody model's default runs this same iteration compiled, position by position
(kernel.newton_kernel, which reads ARMIJO, HALVINGS and SEARCH_FROM from here at each call);
this module is its definition and the path of MultibodyModel(kernel="balances" or "numpy").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True, eq=False)
class NewtonResult:
    """Solution (n, k), final residual (n, k), Newton iterations (n,) and convergence flags (n,)."""

    solution: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


#: Armijo's fraction of the first-order decrease a step must achieve, and the most halvings.
ARMIJO = 1e-4
HALVINGS = 12
#: Plain capped steps before the line search starts: while the rack first settles into the
#: mesh, overshooting into a stiff contact costs one step back, far less than the halvings
#: would (0.6 s a run against 1.5 s); what has not converged by then is where Newton cycles.
SEARCH_FROM = 6                 # steps 1-6 plain, the search from the 7th


def newton(evaluate: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
           start: np.ndarray, residual_scale: np.ndarray, step_cap: np.ndarray,
           tolerance: float = 1e-9, max_iterations: int = 40) -> NewtonResult:
    """Solve evaluate(q, rows) = 0 for every row of ``start`` (n, k).

    evaluate(q, rows) returns the residual (m, k), Jacobian (m, k, k) and
    potential (m,) at q (m, k) for the rows ``rows`` of the problem, the
    residual being the potential's gradient. A row has converged when every
    |residual| / residual_scale (k,) is below ``tolerance``; steps are scaled
    down so that no |Δq_i| exceeds step_cap (k,) and, from iteration
    SEARCH_FROM on, halved until the potential decreases (to rounding) by
    ARMIJO of the first-order prediction or the residual halves (:func:`_descend`).
    """
    q = np.array(start, dtype=float)
    n = q.shape[0]
    iterations = np.zeros(n, dtype=int)
    converged = np.zeros(n, dtype=bool)
    rows = np.arange(n)
    r, jac, energy = evaluate(q, rows)
    residual = r.copy()
    for _ in range(max_iterations + 1):
        done = np.all(np.abs(r) < tolerance * residual_scale, axis=1)
        converged[rows[done]] = True
        rows, r, jac, energy = rows[~done], r[~done], jac[~done], energy[~done]
        if rows.size == 0 or iterations[rows].max(initial=0) >= max_iterations:
            break
        step = _solve(jac, -r)
        step /= np.maximum(np.max(np.abs(step) / step_cap, axis=1, keepdims=True), 1.0)
        search = iterations[rows].max() >= SEARCH_FROM
        r, jac, energy, step = _descend(evaluate, q, rows, r, jac, energy, step, residual_scale, search)
        q[rows] += step
        residual[rows] = r
        iterations[rows] += 1
    return NewtonResult(q, residual, iterations, converged)


def _descend(evaluate, q, rows, r, jac, energy, step, scale, search: bool):
    """The step of each row halved (if ``search``) until its potential falls enough, or its
    residual halves; the state there.

    The residual test keeps Newton's last, quadratically converging steps: there the
    potential's fall is below the rounding of the quadrature, which integrates U and its
    gradient over intervals that move with the pose (flank_line), so the two agree only to
    the quadrature's accuracy.
    """
    slope = np.einsum("nk,nk->n", r, step)                  # dU along the step: < 0 (J is positive)
    size = np.max(np.abs(r) / scale, axis=1)
    out_r, out_jac, out_energy, out_step = r.copy(), jac.copy(), energy.copy(), step.copy()
    pending = np.arange(rows.size)
    for halving in range(HALVINGS + 1):
        trial = step[pending] * 0.5 ** halving
        tr, tj, te = evaluate(q[rows[pending]] + trial, rows[pending])
        rounding = 1e-12 * (np.abs(energy[pending]) + 1.0)
        ok = ((te <= energy[pending] + ARMIJO * 0.5 ** halving * slope[pending] + rounding)
              | (np.max(np.abs(tr) / scale, axis=1) < 0.5 * size[pending])
              | (halving == HALVINGS) | (not search))
        take = pending[ok]
        out_r[take], out_jac[take], out_energy[take], out_step[take] = tr[ok], tj[ok], te[ok], trial[ok]
        pending = pending[~ok]
        if pending.size == 0:
            break
    return out_r, out_jac, out_energy, out_step


def _solve(jacobian: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Batched k×k solve. A row without any contact has a singular Jacobian
    (only the spring acts); a diagonal 1e-12 of the largest term keeps it
    solvable, moving it along the spring until contact is made."""
    diagonal = np.einsum("nii->ni", jacobian)
    floor = 1e-12 * np.max(np.abs(diagonal), axis=1, keepdims=True) + 1e-300
    regular = jacobian + np.einsum("ni,ij->nij", floor * np.ones_like(diagonal), np.eye(jacobian.shape[-1]))
    return np.linalg.solve(regular, rhs[..., None])[..., 0]
