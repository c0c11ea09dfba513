"""Coloured sensor noise (issue 13, part 5): slow transducer drift is not an effect.

The floor's sensor noise is white; a bench's transducer also drifts slowly and its frame
vibrates, AR(1) noise x_k = φ x_{k−1} + e_k of standard deviation σ_c. It is estimated from the run
where no effect can be: the difference of the two strokes at the same rack positions, which
cancels everything locked to the rack or the pinion (the CMM's per-space error, a bow, pinion
patterns) and, after a constant and a line in time (friction, a linear drift) are removed, holds
twice the white noise and the two strokes' coloured noise. Its variogram γ(τ) = ½·mean((d_{k+τ} −
d_k)²) at lags τ = 5 … 1000 samples is, in expectation, W·w(τ) + 2σ_c²·a_φ(τ) (W the white part, the
interpolation of the other stroke included; 2σ_c²: the two strokes' noise): w and a_φ the variograms
of unit white and AR(1) stroke differences after the same line is removed, and with the two strokes'
readings of a position sharing part of the noise where they are close in time, near the turning
point (:func:`detrended_variograms`; without the line and the sharing, w = 1 and a_φ = 1 − φ^τ).
W, σ_c² ≥ 0 by least squares for each φ of a grid (1 − φ from 0.3 down to the slowest the run can
show, :data:`SLOWEST`), the best φ kept. Modelling the line and the sharing matters for the slowest
noise, where they take most of it: with the plain 1 − φ^τ, φ 0.999 of 0.4 µm read φ 0.998 of 0.27 µm
(medians of 100 draws), and σ_c²/(1 − φ), what weighs a slow term, 28 µm² at the estimate and 106
under the slowest allowed noise, for a truth of 160; modelled, 0.9986 of 0.32 µm, 91 and 214
(docs/diagnosis.md, "The slowest noise the run cannot rule out").

An effect's χ² gain was weighed under white noise. Under white plus AR(1) noise the variance of
its fitted amplitude grows by

    inflation = 1 + (σ_c/σ_w)² · fᵀRf / fᵀf,   R_ij = φ^|i−j|,

f its fitted contribution (offset removed): about (1 + φ)/(1 − φ) × (σ_c/σ_w)² for a slow f. The
check divides the effect's Δχ² by it; one whose ΔBIC then misses the threshold is explained by the
noise, not an effect (:func:`rackqc.pipeline.diagnose.consistency.drop_noise_explained`).

Near the slowest noise a run can show, φ is poorly determined and read low (0.991-0.998 for a
true 0.999 in a 30 s run), and the inflation of a slow term grows as 1/(1 − φ): at the estimate the
weighing was too light, and a one-line "thermal drift" was concluded in 6 of 50 clean gear sets. So
the weighing takes the slowest noise the variogram cannot rule out as well: among the φ of the grid
at or above the estimate, those whose least-squares misfit is within the 95 % band of the best
(misfit ≤ best × (1 + F₀.₉₅(1, m − 3)/(m − 3)), m lags: the usual F-test of one more parameter,
reading the misfit's scatter off the best fit itself), the slowest, with its own σ_c; a term's Δχ²
is divided by the larger of the two inflations. The report names the estimate.

A sampled variogram always rises a little somewhere, and the least-squares fit then finds a small
"coloured" part in white noise alone (68 % of simulated white runs); near the slowest φ even a
share of 3 % weighs a slow term down sixty-fold. So coloured noise is seen only where the AR(1) fit
at least halves the misfit of a flat variogram (white noise alone): :data:`WHITE_MISFIT_SHARE`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

LAGS = (5, 10, 20, 50, 100, 200, 500, 1000)
#: The slowest noise told from a drift: correlation over at most 1/SLOWEST of the stroke difference.
#: Beyond that, σ_c and φ are no longer separable (only σ_c²(1 − φ) is seen, and σ_c grows without
#: bound as φ → 1); the grid stops at the largest φ the run can show.
SLOWEST = 2.0
_GRID = 60
#: Coloured noise smaller than this share of the white noise's variance is not worth the name.
MIN_SHARE = 0.01
#: The AR(1) fit must bring the variogram's misfit to at most this share of a flat one's (white noise
#: alone, γ = its mean), or no coloured noise is seen. Without it, white noise alone read as coloured
#: in 68 % of 300 simulated rack-drive runs, 11 % with σ_c² beyond a tenth of σ_w², and a slow term's
#: Δχ² was divided by up to 60 for it; with it, 10 % of white runs (the 90th percentile of the fit's
#: improvement on white noise is 0.97, so halving the misfit is that point), and the AR(1) yoke
#: noise of the rates (φ 0.9 and 0.99 at σ 0.2 µm, φ 0.999 at 0.4 µm, on σ_w 0.35 µm) is seen in
#: 99-100 % of 150 simulated runs each (docs/diagnosis.md, "Coloured noise told from white").
WHITE_MISFIT_SHARE = 0.5
#: Coloured noise is *clear* where the fit's improvement on a flat variogram, (misfit_flat − misfit) /
#: misfit, is at least this: the 99th percentile on white noise (3.31 in 400 simulated runs). The
#: model-form findings are weighed only under clear noise: a chance reading of white noise (one run
#: in ten passes WHITE_MISFIT_SHARE) dropped a true roll gain along the stroke in 2 of 15 sessions of
#: tests/diagnose/test_model_form.py, and a dropped finding leaves a confusing list of structures.
CLEAR = 3.3


#: F₀.₉₅(1, k) for k = 1 … 10: the band of misfits one more parameter allows (scipy.stats is not
#: imported here: it costs a command ~0.5 s).
_F95 = (161.45, 18.51, 10.13, 7.71, 6.61, 5.99, 5.59, 5.32, 5.12, 4.96)


@dataclass(frozen=True)
class ColouredNoise:
    """AR(1) sensor noise of one channel: φ per sample, σ (channel unit); ``slowest``: the slowest
    (φ, σ) the run cannot rule out (module docstring), None when that is the estimate itself."""

    phi: float
    sigma: float
    slowest: tuple[float, float] | None = None
    #: (misfit of a flat variogram − the AR(1) fit's) / the AR(1) fit's: how clearly it is not white.
    clarity: float = float("inf")


def estimate_coloured(residual: np.ndarray, rack_position_mm: np.ndarray, direction: np.ndarray,
                      sigma_white: float, sample: np.ndarray | None = None) -> ColouredNoise | None:
    """The channel's AR(1) noise from the stroke difference (module docstring), None when none shows.

    ``sample``: each value's index among the run's samples (its time in samples; default 0, 1, …):
    a channel whose baseline has gaps skips samples, and the two strokes' shared noise at the turn
    goes by the time between their readings."""
    r = np.asarray(residual, float)
    s = np.asarray(rack_position_mm, float)
    d = np.asarray(direction)
    t = np.arange(len(r), dtype=float) if sample is None else np.asarray(sample, float)
    up, down = np.flatnonzero(d > 0), np.flatnonzero(d < 0)
    if len(up) < 3 * LAGS[-1] or len(down) < 3 * LAGS[-1]:
        return None
    order = np.argsort(s[down])
    inside = (s[up] >= s[down].min()) & (s[up] <= s[down].max())
    rows = up[inside]
    diff = r[rows] - np.interp(s[rows], s[down][order], r[down][order])
    # Half the time between the two samples of each position: where the strokes' noise cancels.
    gap = 0.5 * np.abs(np.interp(s[rows], s[down][order], t[down][order]) - t[rows])
    k = np.arange(len(diff), dtype=float)
    diff = diff - np.polyval(np.polyfit(k, diff, 1), k)
    lags = np.array([lag for lag in LAGS if lag < len(diff) // 2])
    gamma = np.array([0.5 * float(np.mean((diff[lag:] - diff[:-lag]) ** 2)) for lag in lags])
    phi_max = 1.0 - SLOWEST / len(diff)
    w, a = _detrended_cached(phi_max, tuple(int(t) for t in lags), np.ascontiguousarray(gap, float).tobytes())
    fits = _fit_variogram(_phi_grid(phi_max), w, a, gamma)
    if not fits:
        return None
    misfit, phi, sigma2 = min(fits)
    if not (np.isfinite(sigma2) and sigma2 > MIN_SHARE * sigma_white ** 2):
        return None
    flat = float(((gamma - gamma.mean()) ** 2).sum())
    if misfit > WHITE_MISFIT_SHARE * flat:
        return None     # a flat variogram (white noise alone) fits about as well
    dof = max(len(lags) - 3, 1)
    band = misfit * (1.0 + _F95[min(dof, len(_F95)) - 1] / dof)
    slow_phi, slow_sigma2 = max((p, v) for m, p, v in fits if p >= phi and m <= band)
    slowest = None if slow_phi == phi else (float(slow_phi), float(np.sqrt(slow_sigma2 / 2.0)))
    return ColouredNoise(float(phi), float(np.sqrt(sigma2 / 2.0)), slowest,
                         (flat - misfit) / misfit if misfit > 0 else float("inf"))


def _phi_grid(phi_max: float) -> np.ndarray:
    """The φ the variogram is fitted for: 1 − φ from 0.3 down to 1 − ``phi_max``, evenly in its log."""
    return 1.0 - np.geomspace(0.3, 1.0 - phi_max, _GRID)


def _fit_variogram(phis: np.ndarray, w: np.ndarray, a: np.ndarray,
                   gamma: np.ndarray) -> list[tuple[float, float, float]]:
    """(misfit, φ, v) of γ(τ) ≈ W·w(τ) + v·a_φ(τ), W and v ≥ 0 by least squares, for each φ of
    ``phis`` where both are: ``w`` the white part's variogram per lag (or per φ and lag), ``a`` the
    AR(1) part's per φ and lag (:func:`detrended_variograms`; for a stroke difference without the
    line removed, 1 and 1 − φ^τ)."""
    w = np.broadcast_to(w, a.shape)
    # Every φ of the grid at once: for each, the 2 × 2 normal equations of the columns [w, a_φ] (well
    # conditioned: the two differ for every φ of the grid), solved in closed form.
    sww, swu, suu = (w * w).sum(axis=1), (w * a).sum(axis=1), (a * a).sum(axis=1)
    swg, sug = w @ gamma, a @ gamma
    det = sww * suu - swu * swu
    white = (suu * swg - swu * sug) / det
    sigma2 = (sww * sug - swu * swg) / det
    misfit = ((white[:, None] * w + sigma2[:, None] * a - gamma[None, :]) ** 2).sum(axis=1)
    ok = (white >= 0) & (sigma2 >= 0)
    return [(float(f), float(p), float(v)) for f, p, v in zip(misfit[ok], phis[ok], sigma2[ok])]


def clear_variogram_cache() -> None:
    """Forget the detrended variograms kept between runs (a benchmark's repeat starts cold)."""
    _detrended_cached.cache_clear()


@functools.lru_cache(maxsize=16)
def _detrended_cached(phi_max: float, lags: tuple[int, ...], gap: bytes) -> tuple[np.ndarray, np.ndarray]:
    """:func:`detrended_variograms` on the grid of ``phi_max``, kept for the next channel of the same
    run (yoke, roll and force share its samples) and the next run of the same stroke: ~12 ms each."""
    w, a = detrended_variograms(_phi_grid(phi_max), np.array(lags), np.frombuffer(gap, float))
    w.setflags(write=False)
    a.setflags(write=False)
    return w, a


def detrended_variograms(phis: np.ndarray, lags: np.ndarray, gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The expected variograms, at ``lags``, of a stroke difference of n = len(gap) samples after a
    line in the sample index is removed: (w of white noise of unit variance, shape (lags,); a of the two
    strokes' AR(1) noise per unit of 2σ_c², shape (φ, lags)).

    The stroke difference's AR(1) part has covariance 2σ_c²·(R − g gᵀ): R_ij = φ^|i−j| (both strokes
    at the same speed), and g_i = φ^gap_i, since the two readings of sample i lie 2·gap_i samples
    apart and so share part of the noise (near the turning point, nearly all). Removing the line is
    the projection M = I − X(XᵀX)⁻¹Xᵀ, X = [1, k]; the variogram of M C M at lag τ is a sum of squared
    lag differences, and the lag difference of X(XᵀX)⁻¹ is the constant τ·q (q its slope's row of
    (XᵀX)⁻¹), so every term is in closed form or telescopes (R·X: sums of φ^|i−m| and m·φ^|i−m|).
    Without this the line removed takes a large part of the slowest noise unseen, and φ 0.999 of 0.4 µm
    read φ 0.998 of 0.27 µm (medians of 100 draws). R is written in the stroke difference's own sample
    order, which assumes its samples are consecutive (a channel without gaps in its baseline)."""
    n = len(gap)
    k = np.arange(n, dtype=float)
    x = np.stack([np.ones(n), k], axis=1)
    q = np.linalg.inv(x.T @ x)[:, 1]                                # lag difference of X Q: τ·q
    lags = np.asarray(lags, int)
    tau = lags.astype(float)
    span = n - tau                                                   # pairs at each lag

    def band(v: np.ndarray) -> np.ndarray:
        """Σ_k (v_{k+τ} − v_k) per lag, telescoped (the last τ minus the first τ): (..., n) -> (..., lags)."""
        c = np.cumsum(v, axis=-1)
        return (c[..., -1:] - c[..., n - 1 - lags]) - c[..., lags - 1]

    line = x @ q                                                     # X q: what the lag differences remove
    # White: R = I.
    w = (2.0 * span - 2.0 * tau * band(line) + span * tau ** 2 * (line @ line)) / (2.0 * span)
    # AR(1): R X q in closed form per φ (sums of φ^|i−m| and of m·φ^|i−m| over the run).
    phi = np.asarray(phis, float)[:, None]
    log_phi = np.log(phi)
    power = np.exp(log_phi * np.arange(n + 1.0))                     # φ^j, j = 0 … n
    a_up = (1.0 - power[:, 1:]) / (1.0 - phi)                        # Σ_{j≤i} φ^j
    both = a_up + a_up[:, ::-1] - 1.0                                # Σ_m φ^|i−m|
    s1 = phi * (1.0 - (k + 1.0) * power[:, :n] + k * power[:, 1:]) / (1.0 - phi) ** 2   # Σ_{j≤i} j φ^j
    r_line = q[0] * both + q[1] * (k * both - s1 + s1[:, ::-1])      # R X q
    r_part = (2.0 * span * (1.0 - phi ** tau) - 2.0 * tau * band(r_line)
              + span * tau ** 2 * (r_line @ line)[:, None])
    # The rank-one part g gᵀ, projected: its lag differences are Δg − τ·(gᵀ X q).
    g = np.exp(log_phi * np.asarray(gap, float)[None, :])
    c = g @ line                                                      # per φ
    dg2 = np.stack([((g[:, t:] - g[:, :-t]) ** 2).sum(axis=1) for t in lags], axis=1)
    g_part = dg2 - 2.0 * tau * c[:, None] * band(g) + span * tau ** 2 * c[:, None] ** 2
    return w, (r_part - g_part) / (2.0 * span)


def inflation(contribution: np.ndarray, noise: ColouredNoise, sigma_white: float) -> float:
    """How much more an amplitude along ``contribution`` varies under the coloured noise (module
    docstring): the larger under the estimate and under the slowest noise the run allows."""
    f = np.asarray(contribution, float)
    f = f - f.mean()
    ff = float(f @ f)
    if ff <= 0:
        return 1.0
    return max(1.0 + (sigma / sigma_white) ** 2 * _frf(f, phi) / ff
               for phi, sigma in ((noise.phi, noise.sigma), *([noise.slowest] if noise.slowest else [])))


def _frf(f: np.ndarray, phi: float) -> float:
    """fᵀRf, R_ij = φ^|i−j|: R f is the forward and the backward exponential smoothing less f (the
    diagonal counted twice)."""
    forward = ar1_smoothing(f, phi)
    backward = ar1_smoothing(f[::-1], phi)[::-1]
    return float(f @ (forward + backward - f))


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
