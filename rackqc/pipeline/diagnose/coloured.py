"""Coloured sensor noise (issue 13, part 5): slow transducer drift is not an effect.

The floor's sensor noise is white; a bench's transducer also drifts slowly and its frame
vibrates, AR(1) noise x_k = φ x_{k−1} + e_k of standard deviation σ_c. It is estimated from the run
where no effect can be: the difference of the two strokes at the same rack positions, which
cancels everything locked to the rack or the pinion (the CMM's per-space error, a bow, pinion
patterns) and, after a constant and a line (friction, a linear drift) are removed, holds twice the
white noise and the two strokes' coloured noise. Its autocovariance c(τ) at two lags beyond the
white noise (τ1 = 5 and τ2 = 50 samples) gives φ = (c(τ2)/c(τ1))^(1/(τ2−τ1)) and
σ_c² = c(τ1)/(2φ^τ1).

An effect's χ² gain was weighed under white noise. Under white plus AR(1) noise the variance of
its fitted amplitude grows by

    inflation = 1 + (σ_c/σ_w)² · fᵀRf / fᵀf,   R_ij = φ^|i−j|,

f its fitted contribution (offset removed): about (1 + φ)/(1 − φ) × (σ_c/σ_w)² for a slow f. The
check divides the effect's Δχ² by it; one whose ΔBIC then misses the threshold is explained by the
noise, not an effect (:func:`rackqc.pipeline.diagnose.consistency.drop_noise_explained`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LAGS = (5, 50)
#: Coloured noise smaller than this share of the white noise's variance is not worth the name.
MIN_SHARE = 0.01


@dataclass(frozen=True)
class ColouredNoise:
    """AR(1) sensor noise of one channel: φ per sample, σ (channel unit)."""

    phi: float
    sigma: float


def estimate_coloured(residual: np.ndarray, rack_position_mm: np.ndarray, direction: np.ndarray,
                      sigma_white: float) -> ColouredNoise | None:
    """The channel's AR(1) noise from the stroke difference (module docstring), None when none shows."""
    r = np.asarray(residual, float)
    s = np.asarray(rack_position_mm, float)
    d = np.asarray(direction)
    up, down = np.flatnonzero(d > 0), np.flatnonzero(d < 0)
    if len(up) < 4 * LAGS[1] or len(down) < 4 * LAGS[1]:
        return None
    order = np.argsort(s[down])
    inside = (s[up] >= s[down].min()) & (s[up] <= s[down].max())
    rows = up[inside]
    diff = r[rows] - np.interp(s[rows], s[down][order], r[down][order])
    diff = diff - np.polyval(np.polyfit(s[rows], diff, 1), s[rows])
    c1, c2 = (float(np.mean(diff[:-lag] * diff[lag:])) for lag in LAGS)
    if not (c1 > 0 and c2 > 0 and c2 < c1):
        return None
    phi = (c2 / c1) ** (1.0 / (LAGS[1] - LAGS[0]))
    sigma2 = c1 / (2.0 * phi ** LAGS[0])
    if not (np.isfinite(sigma2) and sigma2 > MIN_SHARE * sigma_white ** 2):
        return None
    return ColouredNoise(float(phi), float(np.sqrt(sigma2)))


def inflation(contribution: np.ndarray, noise: ColouredNoise, sigma_white: float) -> float:
    """How much more an amplitude along ``contribution`` varies under the coloured noise (module docstring)."""
    f = np.asarray(contribution, float)
    f = f - f.mean()
    ff = float(f @ f)
    if ff <= 0:
        return 1.0
    # R f = forward + backward exponential smoothing − f (the diagonal counted twice).
    forward = ar1_smoothing(f, noise.phi)
    backward = ar1_smoothing(f[::-1], noise.phi)[::-1]
    frf = float(f @ (forward + backward - f))
    return 1.0 + (noise.sigma / sigma_white) ** 2 * frf / ff


def ar1_smoothing(f: np.ndarray, phi: float) -> np.ndarray:
    """The AR(1) filter 1 / (1 − φ z⁻¹): y[t] = f[t] + φ y[t−1], y[−1] = 0, for 0 ≤ φ < 1.

    What ``scipy.signal.lfilter([1], [1, -phi], f)`` computes, written here because
    importing scipy.signal costs a command 0.5–0.9 s (it imports scipy.stats). Within a
    block, y[k] = φᵏ (Σⱼ≤ₖ f[j] φ⁻ʲ + φ y[−1]), a cumulative sum; blocks are short enough
    that φ⁻ᵏ stays below e²⁰⁰, and each block carries the last y into the next.
    """
    f = np.asarray(f, float)
    if phi <= 0.0:
        return f.copy()
    block = max(1, int(200.0 / -np.log(phi)))
    y = np.empty_like(f)
    carry = 0.0
    for start in range(0, f.size, block):
        segment = f[start:start + block]
        decay = phi ** np.arange(segment.size)
        y[start:start + segment.size] = decay * (np.cumsum(segment / decay) + phi * carry)
        carry = y[start + segment.size - 1]
    return y
