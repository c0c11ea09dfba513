"""A problem restricted to parts of the run (folds, revolution segments), from per-block Gram sums.

The consistency checks fit the same linear terms on several parts of one run: the two training
halves of the out-of-sample check, one segment a pinion revolution for the per-revolution check.
:meth:`Problem.restrict <rackqc.pipeline.diagnose.problem.Problem.restrict>` builds each part's
whitener and whitens every vector again over the part's samples; here the plain inner products
are summed once per block of samples (a fold's or a segment's label) and a part's GLS Gram is a
small computation on the sums of its blocks. With B the per-space basis on the part's samples,
r = (σ_w/σ_s)² and every Gram C taken about the part's mean (the offset eliminated),

    whitened Gram = (C_VV − C_BVᵀ (C_BB + r·I)⁻¹ C_BV) / σ_w²,   GLS offsets = μ_V − μ_Bᵀ (C_BB + r·I)⁻¹ C_BV,

each C the sum of its blocks' (:class:`BlockSums`; docs/performance.md, "Diagnosis"). The parts'
fits are those of ``problem.restrict`` (tests/diagnose/test_fast_numerics.py) for linear terms;
a nonlinear term is fitted by its tangent there, as the checks do.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from rackqc.pipeline.diagnose.gls import Whitener, _spd_inverse
from rackqc.pipeline.diagnose.problem import Channel, ChannelGram, Problem, Term


def problem_parts(problem: Problem, labels: np.ndarray, groups: Sequence[Sequence[int]]) -> list[Problem]:
    """``problem`` on the run samples whose label (int, over the run) is in each group: one Problem a
    group, fitted from per-label Gram sums (:class:`PartGram`; linear terms only)."""
    sums = {name: BlockSums(ch, np.asarray(labels)[ch.rows]) for name, ch in problem.channels.items()}
    out = []
    for group in groups:
        channels, cache = {}, {}
        for name, ch in problem.channels.items():
            inside = np.isin(sums[name].labels, list(group))
            part = Channel(name, ch.rows[inside], ch.y[inside], _part_whitener(ch, inside, sums[name], group))
            channels[name] = part
            cache[name] = PartGram(part, sums[name], tuple(group))
        out.append(Problem(channels, problem.terms, cache))
    return out


def _part_whitener(ch: Channel, inside: np.ndarray, sums: "BlockSums", group) -> Whitener:
    """The part's whitener as :meth:`Whitener.of` makes it, its K inverted from the blocks' sums;
    the sparse basis is the whole channel's rows taken (a fit here never whitens a vector)."""
    noise = ch.noise.restrict(inside)
    if not sums.random:
        return Whitener(noise, np.array([[1.0 / max(int(inside.sum()), 1)]]), False)
    B = ch.whitener._B[np.flatnonzero(inside)]
    return Whitener(noise, sums.inverse(group), True, B, B.T.tocsr())


class BlockSums:
    """One channel's inner products per block label, of the per-space basis B and the vectors V (the
    residual and the terms' [intercept, columns] in :class:`ChannelGram`'s order): each block's
    samples, its means and its Gram of [B, V] about those means.

    About the means, because the offset is eliminated exactly then: a part's Gram about its own mean
    is the sum of its blocks' plus the between-block scatter Σ n_k (μ_k − μ)(μ_k − μ)ᵀ, no difference
    of large numbers. The raw sums VᵀV − (ZᵀV)ᵀK⁻¹(ZᵀV), Z = [1, B], cancel to a few digits for a
    per-tooth pattern's mean (it is the offset), and the rank rule (linalg.RCOND) then called that
    direction observable on a revolution segment: a standard error of 1.8 mm beside 0.9 µm ones."""

    def __init__(self, channel: Channel, labels: np.ndarray):
        self.channel, self.labels = channel, labels
        noise = channel.noise
        self.random = noise.sigma_space > 0 and noise.basis.shape[1] > 0
        self.spaces = noise.basis.shape[1] if self.random else 0
        self.ridge = (noise.sigma_white / noise.sigma_space) ** 2 if self.random else 0.0
        self.where = {int(k): np.flatnonzero(labels == k) for k in np.unique(labels)}
        self.count = {k: len(rows) for k, rows in self.where.items()}
        first = np.column_stack([noise.basis[:, :self.spaces], channel.y])
        self.mean, self.centred, self.G = {}, {}, {}
        for k, rows in self.where.items():
            self.mean[k] = first[rows].mean(axis=0)
            self.centred[k] = first[rows] - self.mean[k]
            self.G[k] = self.centred[k].T @ self.centred[k]
        self.index: dict = {None: slice(0, 1)}
        self.size = 1
        self._inverse: dict = {}

    def block(self, term: Term) -> slice:
        """Where the term's [intercept, columns] stand among the vectors (added on first use)."""
        if term not in self.index:
            rows, name = self.channel.rows, self.channel.name
            plain = np.column_stack([term.intercept[name][rows], term.columns[name][rows]])
            for k, where in self.where.items():
                mean = plain[where].mean(axis=0)
                new = plain[where] - mean
                cross = self.centred[k].T @ new
                self.G[k] = np.block([[self.G[k], cross], [cross.T, new.T @ new]])
                self.mean[k] = np.concatenate([self.mean[k], mean])
                self.centred[k] = np.hstack([self.centred[k], new])
            self.index[term] = slice(self.size, self.size + plain.shape[1])
            self.size += plain.shape[1]
        return self.index[term]

    def summed(self, group) -> tuple[np.ndarray, np.ndarray, int]:
        """(Gram about the group's mean, the group's mean, samples) of [B, V] over the group's blocks."""
        mine = [k for k in group if k in self.where]
        n = sum(self.count[k] for k in mine)
        mean = sum(self.count[k] * self.mean[k] for k in mine) / max(n, 1)
        G = sum(self.G[k] + self.count[k] * np.outer(self.mean[k] - mean, self.mean[k] - mean) for k in mine)
        return G, mean, n

    def inverse(self, group) -> np.ndarray:
        """K⁻¹ of the group's samples (K = ZᵀZ + diag(0, r·I), Z = [1, B]), as the part's whitener holds it."""
        key = tuple(group)
        if key not in self._inverse:
            G, mean, n = self.summed(group)
            S = self.spaces
            K = np.empty((1 + S, 1 + S))
            K[0, 0], K[0, 1:], K[1:, 0] = n, n * mean[:S], n * mean[:S]
            K[1:, 1:] = G[:S, :S] + n * np.outer(mean[:S], mean[:S]) + self.ridge * np.eye(S)
            self._inverse[key] = _spd_inverse(K)
        return self._inverse[key]


class PartGram(ChannelGram):
    """:class:`ChannelGram` of one part of a channel, read off :class:`BlockSums` (module docstring):
    the same Gw, Gp, sums and offsets, without whitening a vector."""

    def __init__(self, channel: Channel, sums: BlockSums, group: tuple[int, ...]):
        self.channel, self.n, self._sums, self._group = channel, channel.n, sums, group
        self.index = sums.index
        self._at = -1                      # vectors the matrices below were summed for

    def block(self, term: Term) -> slice:
        return self._sums.block(term)

    @property
    def size(self) -> int:
        return self._sums.size

    def _update(self) -> None:
        if self._at == self._sums.size:
            return
        G, mean, n = self._sums.summed(self._group)
        S = self._sums.spaces
        V, mean_v = G[S:, S:], mean[S:]
        if S:
            # The per-space errors c = (C_BB + r·I)⁻¹ C_BV about the mean, then the offset μ_V − μ_Bᵀ c.
            c = np.linalg.solve(G[:S, :S] + self._sums.ridge * np.eye(S), G[:S, S:])
            white, offsets = V - G[:S, S:].T @ c, mean_v - mean[:S] @ c
        else:
            white, offsets = V, mean_v
        self._Gw = white / self.channel.noise.sigma_white ** 2
        self._Gp, self._plain_sums, self._offsets = V + n * np.outer(mean_v, mean_v), n * mean_v, offsets
        self._at = self._sums.size

    @property
    def Gw(self) -> np.ndarray:
        self._update()
        return self._Gw

    @property
    def Gp(self) -> np.ndarray:
        self._update()
        return self._Gp

    @property
    def sums(self) -> np.ndarray:
        self._update()
        return self._plain_sums

    @property
    def offsets(self) -> np.ndarray:
        self._update()
        return self._offsets

    def vectors(self, term, white: bool = True) -> np.ndarray:
        raise NotImplementedError("a part's Gram is summed per block: it fits linear terms (tangents) only")
