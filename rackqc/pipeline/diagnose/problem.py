"""One run's diagnosis problem: the residual channels, their noise, the candidate terms.

A *term* is one effect prepared for one run. Effects are generic — an effect
is only ``contribution(ctx, params)`` — but most are linear in their
parameters; that is found out numerically (columns from unit steps, checked at
random points inside the bounds), and a linear term is then fitted exactly and
in closed form. Any other term is fitted by nonlinear least squares.
"""

from __future__ import annotations

import math
import warnings
import zlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping

import numpy as np

from rackqc.effects.base import Effect, EffectContext, Parameter
from rackqc.pipeline.diagnose.blocks import block_gains, passes_test
from rackqc.pipeline.diagnose.gls import Whitener
from rackqc.pipeline.diagnose.linalg import scaled_rank
from rackqc.pipeline.diagnose.noise import NoiseModel, estimate_noise, sensor_noise, space_basis, structure_blocks

#: Relative mismatch below which an effect counts as linear in its parameters.
LINEAR_TOLERANCE = 1e-8
#: A generic block holding structure at this level (against the offset-only noise model) is kept out of σ_s.
BLOCK_ALPHA = 0.01
#: A parameter in deg (rad) whose bounds span a full turn is a phase: periodic, started around the circle.
TURN = {"deg": 360.0, "°": 360.0, "rad": 2 * math.pi}


@dataclass(frozen=True, eq=False)
class Channel:
    """One residual channel: the samples it has, measured − predicted there, its noise."""

    name: str
    rows: np.ndarray          # indices into the run's samples
    y: np.ndarray             # measured − predicted at rows (offset not removed)
    whitener: Whitener

    @property
    def noise(self) -> NoiseModel:
        return self.whitener.noise

    @property
    def n(self) -> int:
        return len(self.rows)


@dataclass(frozen=True, eq=False)
class Term:
    """An effect prepared for one run.

    ``channels``: the effect's channels the run has. A linear term carries its
    ``intercept`` and ``columns`` per channel (over all samples of the run),
    ``contribution = intercept + columns @ params``. Terms compare by identity.
    """

    effect: Effect
    ctx: EffectContext
    channels: tuple[str, ...]
    linear: bool
    intercept: Mapping[str, np.ndarray] = field(default_factory=dict)
    columns: Mapping[str, np.ndarray] = field(default_factory=dict)
    tangent_of: "Term | None" = None      # set on the linear tangent of a nonlinear term

    @property
    def name(self) -> str:
        return self.effect.name

    # The parameter vectors are read on every fit (hundreds a diagnosis): computed once, read-only.
    @cached_property
    def parameters(self) -> tuple[Parameter, ...]:
        return tuple(self.effect.parameters)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @cached_property
    def lower(self) -> np.ndarray:
        return _frozen(np.array([p.lower for p in self.parameters], dtype=float))

    @cached_property
    def upper(self) -> np.ndarray:
        return _frozen(np.array([p.upper for p in self.parameters], dtype=float))

    @cached_property
    def guess(self) -> np.ndarray:
        return _frozen(np.clip([p.guess for p in self.parameters], self.lower, self.upper))

    @cached_property
    def period(self) -> np.ndarray:
        """Per parameter: its period if it is a phase, else 0."""
        return _frozen(np.array([_period(p) for p in self.parameters]))

    @cached_property
    def fit_lower(self) -> np.ndarray:
        """Bounds as the fit uses them: phases are periodic and unbounded."""
        return _frozen(np.where(self.period > 0, -np.inf, self.lower))

    @cached_property
    def fit_upper(self) -> np.ndarray:
        return _frozen(np.where(self.period > 0, np.inf, self.upper))

    def linearized(self, values: np.ndarray) -> "Term":
        """This term as a linear one, tangent at ``values`` (exact for a linear term)."""
        if self.linear:
            return self
        values = np.asarray(values, dtype=float)
        # One tangent a point: the selection's next step, its confirmation and the three consistency
        # checks linearize at the same fit, and a Term they share is one set of Gram vectors, not five.
        key = values.tobytes()
        if key not in self._tangents:
            span = np.where(self.period > 0, self.period, self.upper - self.lower)
            f0, columns = _tangent(self.effect, self.ctx, values, 1e-6 * span, self.channels)
            intercept = {c: f0[c] - columns[c] @ values for c in self.channels}
            self._tangents[key] = Term(self.effect, self.ctx, self.channels, linear=True, intercept=intercept,
                                       columns=columns, tangent_of=self)
        return self._tangents[key]

    @cached_property
    def _tangents(self) -> dict:
        return {}

    def contribution(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """The term's change of each of its channels, all samples of the run."""
        if self.linear:
            return {c: self.intercept[c] + self.columns[c] @ values for c in self.channels}
        return _evaluate(self.effect, self.ctx, values, self.channels)

    def as_dict(self, values: np.ndarray) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, values)}


def _frozen(values: np.ndarray) -> np.ndarray:
    values.flags.writeable = False
    return values


def _period(p: Parameter) -> float:
    turn = TURN.get(p.unit.strip())
    return turn if turn and p.upper - p.lower >= turn * (1 - 1e-9) else 0.0


def _evaluate(effect: Effect, ctx: EffectContext, values, channels) -> dict[str, np.ndarray]:
    out = effect.contribution(ctx, {p.name: float(v) for p, v in zip(effect.parameters, values)})
    n = len(ctx.kinematics.time_s)
    return {c: np.broadcast_to(np.asarray(out.get(c, 0.0), dtype=float), (n,)) for c in channels}


def _tangent(effect: Effect, ctx: EffectContext, values: np.ndarray, steps: np.ndarray, channels):
    """The contribution at ``values`` and its finite-difference columns, one step per parameter."""
    f0 = _evaluate(effect, ctx, values, channels)
    columns = {c: np.empty((len(f0[c]), len(values))) for c in channels}
    for i, h in enumerate(steps):
        p = values.copy()
        p[i] += h
        fi = _evaluate(effect, ctx, p, channels)
        for c in channels:
            columns[c][:, i] = (fi[c] - f0[c]) / h
    return f0, columns


def prepare_term(effect: Effect, ctx: EffectContext, channels: tuple[str, ...]) -> Term:
    """The effect for this run, as a linear term when its contribution is affine in its parameters."""
    probe = Term(effect, ctx, channels, linear=False)
    p0, lo, hi = probe.guess, probe.lower, probe.upper
    # Unit steps toward the far bound: the columns are exact for an affine effect.
    steps = np.where(hi - p0 >= p0 - lo, 0.5 * (hi - p0), -0.5 * (p0 - lo))
    f0, columns = _tangent(effect, ctx, p0, steps, channels)
    rng = np.random.default_rng(zlib.crc32(effect.name.encode()))
    for _ in range(2):
        p = rng.uniform(lo, hi)
        actual = _evaluate(effect, ctx, p, channels)
        for c in channels:
            predicted = f0[c] + columns[c] @ (p - p0)
            scale = max(np.max(np.abs(actual[c])), np.max(np.abs(predicted)), 1e-300)
            if not np.max(np.abs(actual[c] - predicted)) <= LINEAR_TOLERANCE * scale:
                return probe
    intercept = {c: f0[c] - columns[c] @ p0 for c in channels}
    return Term(effect, ctx, channels, linear=True, intercept=intercept, columns=columns)


class ChannelGram:
    """Inner products of one channel's vectors: the residual and the blocks [intercept, columns] of terms.

    Whitened (for χ²) and plain (for the residual's sum of squares after the
    GLS offset), grown as terms are added, so a linear model of any set of
    added terms is fitted from small matrices alone. The vectors are the rows of
    arrays with room to grow (doubled when full), so adding a term copies only its
    own vectors and multiplies the contiguous rows so far once; a fit reads the
    few blocks it uses as views.
    """

    def __init__(self, channel: Channel):
        self.channel = channel
        self.n = channel.n
        y = channel.y[:, None]
        white = channel.whitener.whiten(y)
        self._white = np.empty((INITIAL_VECTORS, white.shape[0]))
        self._plain = np.empty((INITIAL_VECTORS, self.n))
        self._white[:1], self._plain[:1] = white.T, y.T
        self.size = 1                            # vectors so far: the residual, then the terms' blocks
        self.index: dict = {None: slice(0, 1)}
        self.Gw = white.T @ white
        self.Gp = y.T @ y
        self.sums = y.sum(axis=0)
        self.offsets = channel.whitener.nuisance(y)[0]

    def block(self, term: Term) -> slice:
        """Where the term's [intercept, columns] stand among the vectors (added on first use)."""
        if term not in self.index:
            rows = self.channel.rows
            plain = np.column_stack([term.intercept[self.channel.name][rows],
                                     term.columns[self.channel.name][rows]])
            white = self.channel.whitener.whiten(plain)
            self.Gw = _grow(self.Gw, self._white[:self.size], white)
            self.Gp = _grow(self.Gp, self._plain[:self.size], plain)
            self.sums = np.concatenate([self.sums, plain.sum(axis=0)])
            self.offsets = np.concatenate([self.offsets, self.channel.whitener.nuisance(plain)[0]])
            here = slice(self.size, self.size + plain.shape[1])
            if here.stop > self._white.shape[0]:
                room = max(2 * self._white.shape[0], here.stop)
                self._white = _widened(self._white, room)
                self._plain = _widened(self._plain, room)
            self._white[here], self._plain[here] = white.T, plain.T
            self.size = here.stop
            self.index[term] = here
        return self.index[term]

    def vectors(self, term: Term | None, white: bool = True) -> np.ndarray:
        """The term's [intercept, columns] (None: the residual), whitened or plain; a view."""
        return (self._white if white else self._plain)[self.block(term) if term is not None else slice(0, 1)].T

    def combination(self, weights: Mapping, white: bool = True) -> np.ndarray:
        """Σ over blocks of block @ weight: ``weights`` maps a term (None: the residual) to the
        coefficients of its [intercept, columns]; whitened vectors, or the plain ones."""
        out = None
        for term, a in weights.items():
            part = self.vectors(term, white) @ a
            out = part if out is None else out + part
        return out

    def rss(self, a: np.ndarray) -> float:
        """Plain sum of squares of Σ a_i v_i minus its GLS offset."""
        o, total = float(self.offsets @ a), float(self.sums @ a)
        return float(a @ self.Gp @ a - 2 * o * total + self.n * o * o)


#: Room for this many vectors when a channel's Gram is started (the residual and a dozen terms).
INITIAL_VECTORS = 64


def _widened(vectors: np.ndarray, rows: int) -> np.ndarray:
    out = np.empty((rows, vectors.shape[1]))
    out[:vectors.shape[0]] = vectors
    return out


def _grow(G: np.ndarray, old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """G with the new vectors' products; ``old``: the vectors so far as rows."""
    cross = old @ new
    return np.block([[G, cross], [cross.T, new.T @ new]])


@dataclass(frozen=True, eq=False)
class Problem:
    """Residual channels and candidate terms of one run (or of a part of it, for a fold)."""

    channels: Mapping[str, Channel]
    terms: Mapping[str, Term]
    _cache: dict = field(default_factory=dict, repr=False)

    def gram(self, channel: str) -> ChannelGram:
        if channel not in self._cache:
            self._cache[channel] = ChannelGram(self.channels[channel])
        return self._cache[channel]

    def white_contribution(self, term: Term, values: np.ndarray) -> dict[str, np.ndarray]:
        """Whitened contribution of a term, per channel of the problem it touches."""
        full = term.contribution(values)
        return {c: self.channels[c].whitener.whiten(full[c][self.channels[c].rows]) for c in self.touched(term)}

    def touched(self, term: Term) -> tuple[str, ...]:
        return tuple(c for c in term.channels if c in self.channels)

    def channels_of(self, name: str) -> tuple[str, ...]:
        return self.touched(self.terms[name])

    def rank(self, name: str) -> int:
        """Number of parameters the data can tell apart (a per-tooth pattern's mean is the offset)."""
        key = ("rank", name)
        if key not in self._cache:
            t = self.terms[name]
            if t.linear:
                self._cache[key] = scaled_rank(sum(_columns_gram(self.gram(c), t) for c in self.touched(t)))
            else:
                self._cache[key] = len(t.parameters)
        return self._cache[key]

    def samples(self, channels) -> int:
        return sum(self.channels[c].n for c in channels if c in self.channels)

    def restrict(self, keep: np.ndarray) -> "Problem":
        """The same problem on the run samples where ``keep`` (bool over the run) is true."""
        out = {}
        for name, ch in self.channels.items():
            inside = keep[ch.rows]
            out[name] = Channel(name, ch.rows[inside], ch.y[inside], Whitener.of(ch.noise.restrict(inside)))
        return Problem(out, self.terms)


def _columns_gram(gram: ChannelGram, term: Term) -> np.ndarray:
    s = gram.block(term)
    return gram.Gw[s.start + 1:s.stop, s.start + 1:s.stop]


def first_noise(y: np.ndarray, basis: np.ndarray, blocks: Mapping[str, np.ndarray]) -> NoiseModel:
    """The noise model the diagnosis starts from (docs/diagnosis.md, "The noise floor").

    As long as a generic block holds structure at the :data:`BLOCK_ALPHA`
    level (likelihood ratio, σ_s profiled under both hypotheses; the blocks
    already kept held free), it is kept out; then σ_s by REML with the offset
    and the kept blocks. A real bow or pinion pattern thereby stays out of the
    CMM-scatter estimate, one uncovering the next (a large runout hides a small
    bow until it is removed); where none is, the estimate keeps all the tooth
    spaces' degrees of freedom instead of spending half of them on blocks that
    hold nothing, which can make it low by a factor two.
    """
    one = np.ones((len(y), 1))
    sigma_w = sensor_noise(y)
    kept: list[np.ndarray] = []
    pending = dict(blocks)
    while pending and sigma_w > 0:
        gains = block_gains(y, basis, sigma_w, np.column_stack([one] + kept), pending)
        found = [b for b, g in gains.items() if passes_test(*g, BLOCK_ALPHA)]
        if not found:
            break
        kept += [pending.pop(b) for b in found]
    return estimate_noise(y, basis, np.column_stack([one] + kept), sigma_white=sigma_w)


def build_problem(raw: Mapping[str, np.ndarray], ctx: EffectContext, effects: list[Effect]) -> Problem:
    """Channels with their noise models, and every effect that touches one of them as a term.

    ``raw``: measured − predicted per channel (NaN where there is none).
    """
    kin, product, rack = ctx.kinematics, ctx.product, ctx.rack
    basis_all = space_basis(rack.position_mm, kin.rack_position_mm)
    channels = {}
    for name, values in raw.items():
        rows = np.flatnonzero(np.isfinite(values) & np.all(np.isfinite(basis_all), axis=1))
        basis = basis_all[rows]
        basis = basis[:, np.abs(basis).sum(axis=0) > 0]
        blocks = structure_blocks(kin.rack_position_mm[rows], kin.pinion_angle_deg[rows], product.pinion.teeth)
        channels[name] = Channel(name, rows, values[rows], Whitener.of(first_noise(values[rows], basis, blocks)))
    terms = {}
    for effect in effects:
        touched = tuple(c for c in effect.channels if c in channels)
        if not touched:
            continue
        try:
            term = prepare_term(effect, ctx, touched)
            probe = term.contribution(term.guess)
        except Exception as exc:  # one faulty (plug-in) effect must not stop the diagnosis of the run
            warnings.warn(f"effect '{effect.name}' failed on this run and is left out: {type(exc).__name__}: {exc}",
                          RuntimeWarning, stacklevel=2)
            continue
        if not all(np.all(np.isfinite(probe[c][channels[c].rows])) for c in touched):
            warnings.warn(f"effect '{effect.name}' gives non-finite values on this run; left out",
                          RuntimeWarning, stacklevel=2)
            continue
        terms[effect.name] = term
    return Problem(channels, terms)
