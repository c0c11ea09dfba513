"""Does a block of generic columns hold structure in a residual? A likelihood ratio, σ_s profiled.

Used to decide which generic low-order blocks (a cubic in position, anything
locked to the pinion) hold structure, before and after the diagnosis, so that
they are kept out of the CMM-scatter estimate exactly when they would bias it.
The per-space CMM scatter can itself explain a pattern that is the same in
both strokes, so the two hypotheses — "random per space" and "this block" —
are compared each with its own best σ_s (maximum likelihood), not under one
fixed noise model that has already taken the pattern for scatter.
"""

from __future__ import annotations

import math

import numpy as np

# chdtri(df, p): the chi-square value exceeded with probability p (scipy.stats.chi2.isf(p, df)),
# from scipy.special: scipy.stats costs a command 0.3 s of imports.
from scipy.special import chdtri

from rackqc.pipeline.diagnose.linalg import scaled_rank
from rackqc.pipeline.diagnose.noise import deviance


def block_gains(residual: np.ndarray, basis: np.ndarray, sigma_white: float, held: np.ndarray,
                blocks: dict[str, np.ndarray]) -> dict[str, tuple[float, int]]:
    """Per block: (likelihood-ratio statistic, identifiable columns) of adding it to the fixed effects
    ``held`` (which include the offset)."""
    base = deviance(residual, basis, held, sigma_white)
    rank = scaled_rank(held.T @ held)
    out = {}
    for name, block in blocks.items():
        both = np.column_stack([held, block])
        out[name] = (base - deviance(residual, basis, both, sigma_white), scaled_rank(both.T @ both) - rank)
    return out


def passes_bic(gain: float, q: int, n: int, threshold: float) -> bool:
    """ΔBIC = −gain + q ln n at or below the threshold."""
    return q > 0 and -gain + q * math.log(max(n, 2)) <= threshold


def passes_test(gain: float, q: int, alpha: float) -> bool:
    """The statistic beyond the (1 − alpha) point of χ²_q."""
    return q > 0 and gain > chdtri(q, alpha)
