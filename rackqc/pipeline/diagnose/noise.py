"""The noise floor of a channel: what no missing effect could explain.

Two parts, both estimated from the run itself:

sensor noise σ_w
    White in time. From second differences, which cancel anything locally
    linear (offsets, drift, smooth shapes, slow periodic effects):
    ``σ_w² = mean(Δ²r²) / 6`` over the samples whose |Δ²r| is within 5
    robust σ (MAD/0.6745) of the median, so a jump (the stroke reversal under
    friction) does not count. Not the MAD itself: on a quantised channel
    (roll) the median of |Δ²r| moves in whole quantisation steps.

rack-measurement floor σ_s
    The baseline is computed from a CMM report, which carries its own scatter;
    through the model it reaches the bench as one error per tooth space,
    linearly interpolated along the stroke (seed §5.1) and the same in both
    strokes. It is modelled as a random term ``B·c``, ``c ~ N(0, σ_s²)`` per
    space, ``B`` the interpolation matrix of the model itself. σ_s is the
    restricted maximum likelihood (REML) estimate given σ_w. Before the
    diagnosis it is estimated with the offset and those generic low-order
    blocks (:func:`structure_blocks`: a cubic in rack position, any pattern
    locked to the pinion) removed that hold structure
    (:func:`rackqc.pipeline.diagnose.problem.first_noise`), so that a bent rack or a
    pinion error is not taken for CMM scatter; after it, again with the fitted
    effects and the blocks still significant removed (:mod:`rackqc.pipeline.diagnose.floor`).

The floor of the residual RMS is ``sqrt(σ_w² + σ_s²·mean_i Σ_j B_ij²)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.sparse import csr_array

from rackqc.domain.kinematics import tooth_pattern
from rackqc.physics.interpolate import along_stroke
from rackqc.pipeline.diagnose.linalg import RCOND, scaled_eigh

#: Second differences beyond this many robust σ are jumps, not noise.
CLIP_SIGMAS = 5.0
#: Search range of log(σ_s² / σ_w²) for the REML estimate.
LOG_RATIO_RANGE = (-14.0, 12.0)


@dataclass(frozen=True, eq=False)
class NoiseModel:
    """Noise of one channel: white sensor noise plus a random error per tooth space.

    sigma_white: σ_w (channel unit). sigma_space: σ_s (channel unit), 0 when
    the channel shows none. basis: B, (n_samples, n_spaces) interpolation
    weights of the spaces the run touches, for the channel's samples.
    """

    sigma_white: float
    sigma_space: float
    basis: np.ndarray

    @cached_property
    def floor(self) -> float:
        """Expected RMS of a residual that is noise only."""
        weight = float(np.mean(np.sum(self.basis ** 2, axis=1))) if self.basis.size else 0.0
        return math.sqrt(self.sigma_white ** 2 + self.sigma_space ** 2 * weight)

    def restrict(self, rows: np.ndarray) -> "NoiseModel":
        """The same noise for a subset of the samples (a fold)."""
        return NoiseModel(self.sigma_white, self.sigma_space, self.basis[rows])


def sensor_noise(values: np.ndarray) -> float:
    """σ of the white sensor noise from second differences (see module docstring)."""
    values = np.asarray(values, dtype=float)
    d2 = np.diff(values[np.isfinite(values)], 2)
    if d2.size < 3:
        return float("nan")
    centre = np.median(d2)
    scale = 1.4826 * np.median(np.abs(d2 - centre))
    kept = d2[np.abs(d2 - centre) <= CLIP_SIGMAS * scale] if scale > 0 else d2
    return float(np.sqrt(np.mean(kept * kept) / 6.0))


def space_basis(space_position_mm: np.ndarray, rack_position_mm: np.ndarray) -> np.ndarray:
    """B: weight of each tooth space at each sample, the model's own interpolation (seed §5.1).

    Columns of spaces no sample touches are dropped; rows outside the measured
    spaces are NaN (the baseline has no value there either).
    """
    pos = np.asarray(space_position_mm, dtype=float)
    if not np.all(np.isfinite(pos)):
        return np.zeros((len(rack_position_mm), 0))
    basis = along_stroke(pos, np.eye(len(pos)), rack_position_mm).T
    touched = np.nansum(np.abs(basis), axis=0) > 0
    return np.ascontiguousarray(basis[:, touched])


def structure_blocks(rack_position_mm: np.ndarray, pinion_angle_deg: np.ndarray, teeth: int
                     ) -> dict[str, np.ndarray]:
    """Generic low-order structure, by block: ``position`` (Legendre terms 1-3 in rack position)
    and ``pinion`` (one hat per pinion tooth but the first, as the hats sum to one, and the first harmonic)."""
    s = np.asarray(rack_position_mm, dtype=float)
    half = max(np.max(np.abs(s)), 1e-9)
    blocks = {"position": np.polynomial.legendre.legvander(s / half, 3)[:, 1:]}
    theta = np.asarray(pinion_angle_deg, dtype=float)
    if np.all(np.isfinite(theta)) and teeth > 0:
        hats = [tooth_pattern(theta, np.eye(teeth)[k]) for k in range(1, teeth)]
        rad = np.radians(theta)
        blocks["pinion"] = np.column_stack(hats + [np.cos(rad), np.sin(rad)])
    return blocks


def estimate_noise(residual: np.ndarray, basis: np.ndarray, structure: np.ndarray,
                   sigma_white: float | None = None, bound_by: np.ndarray | None = None) -> NoiseModel:
    """σ_w from second differences (unless given), then σ_s by REML given σ_w and the fixed
    effects ``structure`` (columns; include the offset). Rows: the same (finite) samples throughout.

    σ_s is bounded so that the floor does not exceed the RMS of ``bound_by`` (default the residual;
    after the diagnosis, the residual before any effect) after its offset (:func:`max_log_ratio`).
    """
    sigma_w = sensor_noise(residual) if sigma_white is None else sigma_white
    if basis.shape[1] == 0 or not sigma_w > 0:
        return NoiseModel(sigma_w, 0.0, basis)
    _, ratio = profile(residual / sigma_w, basis, structure, restricted=True,
                       upper=max_log_ratio(residual if bound_by is None else bound_by, basis, sigma_w))
    return NoiseModel(sigma_w, sigma_w * math.sqrt(ratio), basis)


#: The floor may exceed the residual's RMS by at most this factor: REML rightly puts σ_s above the
#: plain scatter where fixed effects take some of the spaces' freedom, but not tenfold.
FLOOR_BOUND = 2.0


def max_log_ratio(residual: np.ndarray, basis: np.ndarray, sigma_white: float) -> float:
    """log(σ_s²/σ_w²) at which the floor is :data:`FLOOR_BOUND` × the residual's RMS after its offset:
    the largest σ_s the run can show. Without it REML runs off to σ_s → ∞ when fixed effects lie almost inside the
    per-space span (a cubic is nearly piecewise linear; pinion hats at an in-phase mesh are sums of
    space hats): a huge c·B and a huge fixed effect then cancel, leaving the fixed effect's tiny
    within-space part to fit a within-space model error — floors of 100 µm on a 9 µm residual."""
    r = residual - np.mean(residual)
    weight = float(np.mean(np.sum(basis ** 2, axis=1)))
    excess = max(FLOOR_BOUND ** 2 * float(np.mean(r * r)) - sigma_white ** 2, 1e-12 * sigma_white ** 2)
    return float(np.clip(math.log(excess / (sigma_white ** 2 * weight)), *LOG_RATIO_RANGE))


def deviance(residual: np.ndarray, basis: np.ndarray, structure: np.ndarray, sigma_white: float) -> float:
    """−2 log L (maximum likelihood, σ_s profiled, σ_w given) of the residual with fixed effects ``structure``.

    Differences of deviances between nested ``structure`` are likelihood-ratio statistics.
    """
    return profile(residual / sigma_white, basis, structure, restricted=False)[0]


def profile(y: np.ndarray, B: np.ndarray, X: np.ndarray, restricted: bool,
            upper: float | None = None) -> tuple[float, float]:
    """(min over λ of −2 log L, its λ) for y ~ N(Xβ, I + λBBᵀ), y in units of σ_w; REML if ``restricted``;
    log λ searched up to ``upper`` (default the end of :data:`LOG_RATIO_RANGE`)."""
    criterion, d = _criterion(y, B, X, restricted)
    if not d.size or d.max() <= 0:
        return criterion(-np.inf), 0.0
    grid = np.linspace(*LOG_RATIO_RANGE, 10)
    if upper is not None and upper < grid[-1]:
        # The same grid as unbounded below the bound, so a bound that does not bind changes nothing.
        grid = np.append(grid[grid < upper], max(upper, grid[0]))
    values = criterion(grid)                    # the whole grid in one batched evaluation
    best = int(np.argmin(values))
    if best == 0:
        return min(values[0], criterion(-np.inf)), 0.0     # no per-space scatter to speak of
    lo, hi = grid[best - 1], grid[min(best + 1, len(grid) - 1)]
    found = minimize_scalar(criterion, bounds=(lo, hi), method="bounded", options={"xatol": 1e-2})
    return float(found.fun), math.exp(found.x)


def criterion_at(y: np.ndarray, B: np.ndarray, X: np.ndarray, ratio: float, restricted: bool = True) -> float:
    """−2 log L (REML if ``restricted``) of y (units of σ_w) at the fixed λ = σ_s²/σ_w² = ``ratio``."""
    criterion, _ = _criterion(y, B, X, restricted)
    return criterion(math.log(ratio) if ratio > 0 else -np.inf)


#: The last few bases' (eigenvalues, eigenvectors of BᵀB, sparse Bᵀ), by identity: one channel's B
#: serves every likelihood of its diagnosis (blocks, floor, confirmation), hundreds of them.
_EIGEN: dict[int, tuple] = {}
EIGEN_CACHE = 8


def _basis_eigen(B: np.ndarray) -> tuple[np.ndarray, np.ndarray, csr_array]:
    """(d, U, Bᵀ) with BᵀB = U diag(d) Uᵀ, d clipped at 0; Bᵀ sparse (two nonzeros a sample)."""
    hit = _EIGEN.get(id(B))
    if hit is not None and hit[0] is B:
        return hit[1]
    d, U = np.linalg.eigh(B.T @ B) if B.shape[1] else (np.zeros(0), np.zeros((0, 0)))
    value = (np.clip(d, 0.0, None), U, sparse_basis(B)[1])
    _remember(_EIGEN, B, value)
    return value


#: The last few bases as sparse (B, Bᵀ), by identity: the likelihoods (:func:`_basis_eigen`) and the
#: channel's whitener (:class:`~rackqc.pipeline.diagnose.gls.Whitener`) read the same B, and finding
#: its nonzeros in the dense array was a tenth of preparing a run's problem when each did it.
_SPARSE: dict[int, tuple] = {}


def sparse_basis(B: np.ndarray) -> tuple[csr_array, csr_array]:
    """(B, Bᵀ) as sparse arrays (two nonzeros a sample), Bᵀ transposed from B's, not found again."""
    hit = _SPARSE.get(id(B))
    if hit is not None and hit[0] is B:
        return hit[1]
    sparse = csr_array(B)
    value = (sparse, sparse.T.tocsr())
    _remember(_SPARSE, B, value)
    return value


def _remember(cache: dict, B: np.ndarray, value: tuple) -> None:
    """Keep ``value`` for ``B`` (by identity), the oldest of :data:`EIGEN_CACHE` entries dropped."""
    if len(cache) >= EIGEN_CACHE:
        # Tolerant of another thread (the dashboard's callbacks) evicting the same entry first.
        cache.pop(next(iter(cache), None), None)
    cache[id(B)] = (B, value)


def _criterion(y: np.ndarray, B: np.ndarray, X: np.ndarray, restricted: bool):
    """−2 log L as a function of log λ for y ~ N(Xβ, I + λBBᵀ), and the eigenvalues of BᵀB.

    Woodbury with BᵀB = U diag(d) Uᵀ keeps every evaluation at the size of the
    spaces and the structure columns: (I + λBᵀB)⁻¹ = U diag(1/(1 + λd)) Uᵀ.
    """
    d, U, Bt = _basis_eigen(B)
    UBX, UBy = U.T @ (Bt @ X), U.T @ (Bt @ y)
    XtX, Xty, yty = X.T @ X, X.T @ y, float(y @ y)

    def minus_two_log_l(log_ratio):
        """At one log λ (a float), or at each of an array of them (an array): batched, as the
        grid of :func:`profile` is, the cost is a few calls instead of a few per point."""
        u = np.atleast_1d(np.asarray(log_ratio, dtype=float))
        lam = np.where(np.isfinite(u), np.exp(np.where(np.isfinite(u), u, 0.0)), 0.0)
        w = lam[:, None] / (1.0 + lam[:, None] * d)                      # (points, spaces)
        WX = UBX[None, :, :] * w[:, :, None]
        XVX = XtX - np.swapaxes(WX, 1, 2) @ UBX
        XVy = Xty - np.swapaxes(WX, 1, 2) @ UBy
        # One scaled eigen-decomposition serves the fixed effects' fit and (REML) their log-determinant;
        # the fixed effects may be collinear (a fitted bow lies in the cubic block).
        diag = np.diagonal(XVX, axis1=1, axis2=2)
        scale = np.sqrt(np.where(diag > 0, diag, 1.0))
        ev, V = np.linalg.eigh(XVX / (scale[:, :, None] * scale[:, None, :]))
        keep = ev > RCOND * ev.max(axis=1, keepdims=True)
        proj = (np.swapaxes(V, 1, 2) @ (XVy / scale)[:, :, None])[:, :, 0]
        fitted = np.where(keep, proj * proj / np.where(keep, ev, 1.0), 0.0).sum(axis=1)
        value = np.log1p(lam[:, None] * d).sum(axis=1) + yty - (UBy * w) @ UBy - fitted
        if restricted:
            value += np.where(keep, np.log(np.where(keep, ev, 1.0)) + 2 * np.log(scale), 0.0).sum(axis=1)
        return value if np.ndim(log_ratio) else float(value[0])

    return minus_two_log_l, d
