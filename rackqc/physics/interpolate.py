"""Per-space values along the bench stroke (seed §5.1, last sentence).

"The angles φ and γ are calculated for each rack spacewidth ...; the rack
rolling estimation is obtained by a linear interpolation of the calculated
values." At rack position s the space at y_j = s is on the pinion, so between
two spaces y_j ≤ s < y_{j+1} the model blends their values linearly.
"""

from __future__ import annotations

import numpy as np


def along_stroke(space_position_mm, per_space_values, rack_position_mm):
    """Linear interpolation of per-space values at rack positions (seed §5.1).

    space_position_mm: axial position y_j of each tooth space, mm, shape
        (..., n_spaces), strictly increasing along the last axis.
    per_space_values: the value of each space (any unit), shape (..., n_spaces).
    rack_position_mm: bench rack positions s, mm, shape (..., n_samples).

    Leading axes broadcast like numpy: e.g. positions and values (n_sets,
    n_spaces) with one stroke (n_samples,) or one stroke per set (n_sets,
    n_samples); values (n_quantities, n_sets, n_spaces) interpolate several
    quantities with one search. Returns the values at s, same unit, shape
    (..., n_samples). Outside [y_1, y_N], or for a set whose positions are not
    finite and increasing, the result is NaN: the model does not extrapolate
    beyond the measured spaces, the caller reports it. A NaN value spoils the
    two intervals next to its space.
    """
    pos = np.asarray(space_position_mm, dtype=float)
    values = np.asarray(per_space_values, dtype=float)
    s = np.atleast_1d(np.asarray(rack_position_mm, dtype=float))
    n = pos.shape[-1]
    if n < 2 or values.shape[-1] != n:
        raise ValueError(f"need >= 2 spaces and as many values as positions, got "
                         f"positions {pos.shape} and values {values.shape}")
    # Sets are the leading axes positions and samples share; the values may
    # add axes of their own in front (several quantities).
    n_set_axes = max(pos.ndim, s.ndim) - 1
    full = np.broadcast_shapes(values.shape[:-1], pos.shape[:-1], s.shape[:-1])
    extra, lead = full[:len(full) - n_set_axes], full[len(full) - n_set_axes:]
    flat, frac = _bracket(np.broadcast_to(pos, lead + (n,)), np.broadcast_to(s, lead + s.shape[-1:]))
    # Every set's spaces in one row per quantity, so that a flat index
    # (set * n + j) picks them: np.take on a flat axis is the fast gather.
    table = np.broadcast_to(values, extra + lead + (n,)).reshape(extra + (-1,))
    v0 = np.take(table, flat, axis=-1)
    v1 = np.take(table, flat + 1, axis=-1)
    # (1 - f) a + f b is exact at both ends of an interval (f = 0 and f = 1).
    v0 *= 1.0 - frac
    v1 *= frac
    v0 += v1
    return v0


def _bracket(pos: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat index (set * n + j) of the space with y_j ≤ s, j clipped to 0..n-2,
    and the fraction (s - y_j) / (y_{j+1} - y_j), NaN outside [y_1, y_N].

    pos: (*sets, n) and s: (*sets, n_samples), both broadcast to the sets.
    """
    lead, n = pos.shape[:-1], pos.shape[-1]
    pos_rows = pos.reshape(-1, n)
    s_rows = s.reshape(-1, s.shape[-1])
    # One search per set: numpy has no batched searchsorted, and a loop of
    # 1-D searches beats one search in a flattened, offset array.
    flat = np.empty(s_rows.shape, dtype=np.intp)
    for row, (p, x) in enumerate(zip(pos_rows, s_rows)):
        j = np.searchsorted(p, x, side="right")
        np.clip(j, 1, n - 1, out=j)
        np.add(j, row * n - 1, out=flat[row])
    flat = flat.reshape(lead + s.shape[-1:])
    y0 = np.take(pos_rows, flat)
    frac = s - y0
    frac /= np.take(pos_rows, flat + 1) - y0
    disordered = ~np.all(np.diff(pos, axis=-1) > 0, axis=-1, keepdims=True)
    outside = (s < pos[..., :1]) | (s > pos[..., -1:]) | disordered  # a NaN s is NaN already
    np.copyto(frac, np.nan, where=outside)
    return flat, frac
