"""The one rank rule of diagnosis: curvature matrices are judged with every parameter scaled to unit curvature.

The channels' units differ by orders of magnitude (a roll column in deg has
10¹⁰ times the whitened curvature of a yoke column in µm), so a threshold
relative to the largest eigenvalue of an unscaled matrix would call real
directions unobservable. Scaled, a direction is unobservable when its
curvature is below :data:`RCOND` (a per-tooth pattern's mean, which is the offset).
"""

from __future__ import annotations

import numpy as np

RCOND = 1e-10


def pseudo_inverse(H: np.ndarray) -> np.ndarray:
    """M with β = g0 + M (g − H g0) the minimiser of βᵀHβ − 2gᵀβ nearest to g0; also β's covariance.

    The rank is decided scaled (module docstring); along the unobservable
    directions β stays at g0 in the plain parameter metric, so a per-tooth
    pattern keeps the mean of its guesses tooth by tooth, whatever each
    tooth's weight.
    """
    return pseudo_inverse_and_rank(H)[0]


def pseudo_inverse_and_rank(H: np.ndarray) -> tuple[np.ndarray, int]:
    """(:func:`pseudo_inverse`, :func:`scaled_rank`) of H from one eigen-decomposition."""
    d, w, V = scaled_eigh(H)
    keep = w > RCOND * max(w.max(initial=0.0), 0.0)
    M = (V[:, keep] / w[keep]) @ V[:, keep].T / np.outer(d, d)
    null = V[:, ~keep] / d[:, None]
    if null.shape[1]:
        P = np.eye(len(d)) - null @ np.linalg.solve(null.T @ null, null.T)
        M = P @ M @ P.T
    return M, int(np.sum(keep))


def scaled_rank(H: np.ndarray) -> int:
    """Number of observable directions of a curvature matrix (same scaling and threshold as :func:`pseudo_inverse`)."""
    if H.size == 0:
        return 0
    _, w, _ = scaled_eigh(H)
    return int(np.sum(w > RCOND * max(w.max(), 0.0)))


def scaled_eigh(H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d, w, V): the scales d = sqrt(diag H) and the eigen-decomposition of H / (d dᵀ)."""
    diag = np.diag(H)
    d = np.sqrt(np.where(diag > 0, diag, 1.0))
    w, V = np.linalg.eigh(H / np.outer(d, d))
    return d, w, V
