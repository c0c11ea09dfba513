"""Generalised least squares under a channel's noise model, in whitened form.

For a channel with noise ``w + B·c`` (:mod:`rackqc.pipeline.diagnose.noise`) and a
free offset, :meth:`Whitener.whiten` maps any vector ``u`` of the channel's
samples to the residual of the augmented problem

    min over (o, c) of ‖(u − o − B c)/σ_w‖² + ‖c/σ_s‖²,

whose squared norm is the GLS χ² of ``u`` with the offset profiled out. The
map is linear, so an effect's contribution, its columns and the residual are
whitened alike and every fit downstream is an ordinary least-squares problem.
B has two nonzeros per row (linear interpolation between two spaces), so it is
kept sparse: whitening is called hundreds of times per diagnosis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_array

from rackqc.pipeline.diagnose.noise import NoiseModel, sparse_basis


@dataclass(frozen=True, eq=False)
class Whitener:
    """Whitening with the channel offset (and per-space errors) eliminated."""

    noise: NoiseModel
    _inverse: np.ndarray          # of the (1 + spaces)² normal matrix: small, well conditioned, used hundreds of times
    _random: bool
    _B: csr_array | None = None
    _Bt: csr_array | None = None

    @classmethod
    def of(cls, noise: NoiseModel) -> "Whitener":
        B = noise.basis
        random = noise.sigma_space > 0 and B.shape[1] > 0
        n = B.shape[0]
        if random:
            ones = B.sum(axis=0)
            K = np.empty((1 + B.shape[1],) * 2)
            K[0, 0], K[0, 1:], K[1:, 0] = n, ones, ones
            K[1:, 1:] = B.T @ B + np.eye(B.shape[1]) * (noise.sigma_white / noise.sigma_space) ** 2
            return cls(noise, _spd_inverse(K), True, *sparse_basis(B))
        return cls(noise, np.array([[1.0 / n]]), False)

    @property
    def size(self) -> int:
        """Length of a whitened vector: samples plus (with per-space errors) spaces."""
        return self.noise.basis.shape[0] + (self.noise.basis.shape[1] if self._random else 0)

    def nuisance(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Offset(s) and per-space errors that best explain ``u`` (n, k): one column each."""
        rhs = [u.sum(axis=0, keepdims=True)]
        if self._random:
            rhs.append(self._Bt @ u)
        coef = self._inverse @ np.concatenate(rhs, axis=0)
        return coef[0], coef[1:]

    def whiten(self, u: np.ndarray) -> np.ndarray:
        """Whitened residual of ``u`` (n,) or (n, k) -> (size,) or (size, k)."""
        vector = u.ndim == 1
        u2 = u[:, None] if vector else u
        offset, c = self.nuisance(u2)
        top = u2 - offset
        if self._random:
            top = top - self._B @ c
            out = np.concatenate([top / self.noise.sigma_white, -c / self.noise.sigma_space], axis=0)
        else:
            out = top / self.noise.sigma_white
        return out[:, 0] if vector else out

    def offset(self, u: np.ndarray) -> float:
        """The GLS offset of ``u``."""
        return float(self.nuisance(u[:, None])[0][0])


def _spd_inverse(K: np.ndarray) -> np.ndarray:
    L = np.linalg.cholesky(K)
    Li = np.linalg.solve(L, np.eye(len(K)))
    return Li.T @ Li
