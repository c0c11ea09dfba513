"""Fit a set of terms to a run's residual, with the channel offsets (and per-space errors) as nuisance.

Linear terms are solved in closed form from the cached inner products of
:class:`~rackqc.pipeline.diagnose.problem.ChannelGram`. Nonlinear ones are fitted by
``scipy.optimize.least_squares`` inside their bounds, the linear terms
projected out at every step (variable projection), from several starts around
the circle for phase parameters (the two cheapest starts are refined). Where
the data cannot decide (a per-tooth pattern's mean is the offset) the
parameters stay at their guesses: the solution is the pseudo-inverse one
nearest to the guesses, so such a pattern comes out with the mean of its guesses.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product as cartesian
from typing import Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares, lsq_linear

from rackqc.pipeline.diagnose.linalg import RCOND, pseudo_inverse, scaled_eigh
from rackqc.pipeline.diagnose.problem import Problem, Term

#: Starts per phase parameter, evenly around the circle; of all starts the best REFINED are refined.
PHASE_STARTS = 4
MAX_STARTS = 16
REFINED = 2
#: Relative tolerances of the nonlinear fits: χ² to ~1e-6 is far below any decision made with it.
TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class TermFit:
    """One term's fitted parameters, standard errors (units of the parameters) and covariance (in parameter order)."""

    params: dict[str, float]
    stderr: dict[str, float]
    cov: np.ndarray


@dataclass(frozen=True, eq=False)
class ModelFit:
    """A fitted set of terms.

    values: term name -> fitted parameter vector; fits: the same as
    parameters with standard errors. chi2: GLS χ² over every channel of the
    problem, chi2_by_channel per channel. rss_by_channel: plain sum of squares
    of measured − predicted − offset − Σ terms. offsets: fitted per channel.
    """

    terms: tuple[str, ...]
    values: dict[str, np.ndarray]
    fits: dict[str, TermFit]
    chi2: float
    chi2_by_channel: dict[str, float]
    rss_by_channel: dict[str, float]
    offsets: dict[str, float]

    def rss(self, channel: str) -> float:
        return self.rss_by_channel[channel]


def fit_model(problem: Problem, terms: Sequence[Term | str],
              starts: Mapping[str, Mapping[str, float]] | None = None) -> ModelFit:
    """Fit ``terms`` (Term objects or names of the problem's terms) jointly; see module docstring.

    ``starts``: term name -> parameters to start a nonlinear term from (one
    start instead of the spread of starts).
    """
    terms = [problem.terms[t] if isinstance(t, str) else t for t in terms]
    layout = _Layout(problem, terms)
    nonlinear = [t for t in terms if not t.linear]
    if nonlinear:
        return _fit_nonlinear(layout, nonlinear, starts or {})
    inverse = pseudo_inverse(layout.H)
    return layout.result(_solve(layout.H, layout.g, layout, inverse), inverse)


def model_residuals(problem: Problem, fit: ModelFit, channels: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """Per channel (of ``channels``, default all), at its rows: measured − predicted − offset − Σ terms,
    the terms evaluated exactly."""
    out = {}
    for c in problem.channels if channels is None else channels:
        ch = problem.channels[c]
        u = ch.y.copy()
        for name in fit.terms:
            term = problem.terms[name]
            if c in problem.touched(term):
                u -= term.contribution(fit.values[name])[c][ch.rows]
        out[c] = u - ch.whitener.offset(u)
    return out


# --- layout of one model ------------------------------------------------------------------

class _Layout:
    """A model's linear parameters β and, per channel, where its vectors stand in the channel's Gram."""

    def __init__(self, problem: Problem, terms: list[Term]):
        self.problem, self.terms = problem, terms
        self.linear = [t for t in terms if t.linear]
        widths = [len(t.parameters) for t in self.linear]
        cuts = np.concatenate([[0], np.cumsum(widths)]).astype(int)
        self.slot = {t: slice(cuts[i], cuts[i + 1]) for i, t in enumerate(self.linear)}
        k = int(cuts[-1])
        self.k = k
        self.lower = np.concatenate([t.fit_lower for t in self.linear]) if k else np.zeros(0)
        self.upper = np.concatenate([t.fit_upper for t in self.linear]) if k else np.zeros(0)
        self.guess = np.concatenate([t.guess for t in self.linear]) if k else np.zeros(0)
        # Per channel: the terms' blocks among the channel's Gram vectors. H and g are read off the Gram
        # by index: a model's vectors are a few blocks of many, selected, never multiplied out.
        self.maps = {}
        self.H, self.g = np.zeros((k, k)), np.zeros(k)
        for c in problem.channels:
            gram = problem.gram(c)
            blocks = [(t, gram.block(t)) for t in self.linear if c in problem.touched(t)]
            self.maps[c] = blocks
            if blocks:
                cols = np.concatenate([np.arange(s.start + 1, s.stop) for _, s in blocks])
                slots = np.concatenate([np.arange(self.slot[t].start, self.slot[t].stop) for t, _ in blocks])
                # The target τ: the residual (vector 0) minus every term's intercept.
                targets = np.array([0] + [s.start for _, s in blocks])
                signs = np.array([1.0] + [-1.0] * len(blocks))
                self.H[np.ix_(slots, slots)] += gram.Gw[np.ix_(cols, cols)]
                self.g[slots] += gram.Gw[np.ix_(cols, targets)] @ signs

    def coefficients(self, channel: str, beta: np.ndarray) -> np.ndarray:
        """a with Σ a_i v_i = residual − Σ terms (intercept + columns β) over the channel's Gram vectors."""
        a = np.zeros(self.problem.gram(channel).Gw.shape[0])
        a[0] = 1.0
        for t, s in self.maps[channel]:
            a[s.start] = -1.0
            a[s.start + 1:s.stop] = -beta[self.slot[t]]
        return a

    def by_block(self, channel: str, a: np.ndarray) -> dict:
        """``a`` as ChannelGram.combination weights: the residual's and the model's blocks only."""
        return {None: a[:1]} | {t: a[s] for t, s in self.maps[channel]}

    def result(self, beta: np.ndarray, cov: np.ndarray, theta: np.ndarray = np.zeros(0),
               cov_nl: np.ndarray | None = None, white_nl: Mapping[str, np.ndarray] | None = None,
               plain_nl: Mapping[str, np.ndarray] | None = None) -> ModelFit:
        """The ModelFit of β with covariance ``cov`` (and of the nonlinear terms' θ, covariance ``cov_nl``,
        whose whitened and plain contributions per channel are ``white_nl``, ``plain_nl``)."""
        chi2, rss, offsets = {}, {}, {}
        for c in self.problem.channels:
            gram = self.problem.gram(c)
            a = self.coefficients(c, beta)
            if white_nl and c in white_nl:
                weights = self.by_block(c, a)
                r = gram.combination(weights) - white_nl[c]
                chi2[c] = float(r @ r)
                u = gram.combination(weights, white=False) - plain_nl[c]
                offsets[c] = gram.channel.whitener.offset(u)
                rss[c] = float(np.sum((u - offsets[c]) ** 2))
            else:
                chi2[c] = float(a @ gram.Gw @ a)
                offsets[c] = float(gram.offsets @ a)
                rss[c] = gram.rss(a)
        values, fits = {}, {}
        at = 0
        for t in self.terms:
            if t.linear:
                v, c_t = beta[self.slot[t]], cov[self.slot[t], self.slot[t]]
            else:
                k = len(t.parameters)
                v, c_t = _wrap(t, theta[at:at + k]), cov_nl[at:at + k, at:at + k]
                at += k
            # Unexplained structure in a term's channels widens its errors.
            touched = self.problem.touched(t)
            c_t = c_t * max(1.0, sum(chi2[c] for c in touched) / max(self.problem.samples(touched), 1))
            values[t.name] = v
            fits[t.name] = TermFit(t.as_dict(v), t.as_dict(np.sqrt(np.clip(np.diag(c_t), 0.0, None))), c_t)
        return ModelFit(tuple(t.name for t in self.terms), values, fits, float(sum(chi2.values())), chi2, rss,
                        offsets)


def _solve(H: np.ndarray, g: np.ndarray, layout: _Layout, inverse: np.ndarray | None = None) -> np.ndarray:
    """min βᵀHβ − 2gᵀβ inside the bounds; unobservable directions stay at the guesses.
    ``inverse``: :func:`pseudo_inverse` of H when the caller has it already (it needs it for the covariance)."""
    if H.shape[0] == 0:
        return np.zeros(0)
    g0 = layout.guess
    beta = g0 + (pseudo_inverse(H) if inverse is None else inverse) @ (g - H @ g0)
    if np.all((beta >= layout.lower) & (beta <= layout.upper)):
        return beta
    # Out of bounds: the same quadratic as least squares on a square-root factor R (RᵀR = H, Rᵀb = g),
    # with bounds, and a pull toward the guesses far below any observable curvature for the rest.
    d, w, V = scaled_eigh(H)
    keep = w > RCOND * w.max()
    R = (np.sqrt(w[keep])[:, None] * V[:, keep].T) * d
    b = (V[:, keep].T @ (g / d)) / np.sqrt(w[keep])
    pull = np.sqrt(RCOND) * np.diag(d)
    return lsq_linear(np.vstack([R, pull]), np.concatenate([b, pull @ g0]),
                      bounds=(layout.lower, layout.upper), method="bvls").x


# --- nonlinear terms ----------------------------------------------------------------------

def _fit_nonlinear(layout: _Layout, nonlinear: list[Term], starts: Mapping[str, Mapping[str, float]]) -> ModelFit:
    problem = layout.problem
    channels = list(dict.fromkeys(c for t in layout.terms for c in problem.touched(t)))
    segments, at = {}, 0
    for c in channels:
        n = problem.channels[c].whitener.size
        segments[c] = slice(at, at + n)
        at += n
    # Stacked whitened target and linear columns of the touched channels.
    target = np.zeros(at)
    X = np.zeros((at, layout.k))
    for c in channels:
        gram = problem.gram(c)
        target[segments[c]] = gram.vectors(None)[:, 0]
        for t, _ in layout.maps[c]:
            white = gram.vectors(t)
            target[segments[c]] -= white[:, 0]
            X[segments[c], layout.slot[t]] = white[:, 1:]
    lo = np.concatenate([t.fit_lower for t in nonlinear])
    hi = np.concatenate([t.fit_upper for t in nonlinear])
    scale = np.concatenate([np.where(t.period > 0, t.period, t.upper - t.lower) / 4 for t in nonlinear])
    # Variable projection: the linear parameters are eliminated by projecting on X's column space.
    XtX = X.T @ X
    A = pseudo_inverse(XtX) if layout.k else None

    seen: dict[bytes, np.ndarray] = {}

    def white_nl(theta):
        # The same θ comes back (a start screened, then refined; the solution, its Jacobian and its
        # contributions): each is evaluated and whitened once.
        key = np.asarray(theta, dtype=float).tobytes()
        if key not in seen:
            seen[key] = _white_nl(theta)
        return seen[key]

    def _white_nl(theta):
        out = np.zeros(at)
        i = 0
        for t in nonlinear:
            k = len(t.parameters)
            for c, w in problem.white_contribution(t, theta[i:i + k]).items():
                out[segments[c]] += w
            i += k
        return out

    def projected(theta):
        v = target - white_nl(theta)
        return v if A is None else v - X @ (A @ (X.T @ v))

    candidates = [np.clip(x0, lo, hi) for x0 in _starts(nonlinear, starts)]
    if len(candidates) > REFINED:
        costs = [float(np.sum(projected(x0) ** 2)) for x0 in candidates]
        candidates = [candidates[i] for i in np.argsort(costs)[:REFINED]]
    best = None
    for x0 in candidates:
        found = least_squares(projected, x0, bounds=(lo, hi), x_scale=scale, method="trf",
                              ftol=TOLERANCE, xtol=TOLERANCE, gtol=TOLERANCE, max_nfev=50 * (len(x0) + 1))
        if best is None or found.cost < best.cost:
            best = found
    theta = best.x
    v = target - white_nl(theta)
    beta = _solve(XtX, X.T @ v, layout, A) if layout.k else np.zeros(0)
    if not np.all((beta >= layout.lower) & (beta <= layout.upper)):
        theta, beta = _polish(X, target, white_nl, layout, theta, beta, (lo, hi), scale)
    # Covariance of all parameters from the whitened Jacobian [∂ nonlinear, X].
    Jn = _jacobian(white_nl, theta, scale)
    J = np.column_stack([Jn, X])
    cov = pseudo_inverse(J.T @ J)
    kn = len(theta)
    white, plain = _by_channel(problem, nonlinear, theta, white_nl(theta), segments)
    return layout.result(beta, cov[kn:, kn:], theta, cov[:kn, :kn], white, plain)


def _by_channel(problem: Problem, nonlinear, theta, stacked, segments):
    """Whitened (from the stack) and plain contributions of the nonlinear terms, per channel, at its rows."""
    white = {c: stacked[s] for c, s in segments.items()}
    plain = {c: np.zeros(problem.channels[c].n) for c in segments}
    i = 0
    for t in nonlinear:
        k = len(t.parameters)
        for c, v in t.contribution(theta[i:i + k]).items():
            if c in plain:
                plain[c] += v[problem.channels[c].rows]
        i += k
    return white, plain


def _jacobian(white_nl, theta, scale) -> np.ndarray:
    f0 = white_nl(theta)
    columns = []
    for i in range(len(theta)):
        step = theta.copy()
        h = 1e-6 * scale[i]
        step[i] += h
        columns.append((white_nl(step) - f0) / h)
    return np.column_stack(columns)


def _polish(X, target, white_nl, layout, theta, beta, bounds, scale):
    """All parameters together inside their bounds, when the projected solution leaves them."""
    k = len(theta)
    norms = np.sqrt((X ** 2).sum(axis=0))
    pull = np.sqrt(RCOND) * np.where(norms > 0, norms, 1.0)   # holds unobservable directions at the guesses

    def residual(x):
        return np.concatenate([target - white_nl(x[:k]) - X @ x[k:], pull * (x[k:] - layout.guess)])

    lo = np.concatenate([bounds[0], layout.lower])
    hi = np.concatenate([bounds[1], layout.upper])
    width = np.where(np.isfinite(layout.upper - layout.lower), layout.upper - layout.lower, 1.0)
    found = least_squares(residual, np.clip(np.concatenate([theta, beta]), lo, hi), bounds=(lo, hi),
                          x_scale=np.concatenate([scale, width / 4]), method="trf",
                          ftol=TOLERANCE, xtol=TOLERANCE, gtol=TOLERANCE)
    return found.x[:k], found.x[k:]


def _starts(nonlinear: list[Term], given: Mapping[str, Mapping[str, float]]) -> list[np.ndarray]:
    """Starting points: a given start per term, else the guesses with phases spread around the circle."""
    per_term = []
    for t in nonlinear:
        if t.name in given:
            per_term.append([np.array([given[t.name][n] for n in t.names], dtype=float)])
            continue
        options = [[p0 + period * j / PHASE_STARTS for j in range(PHASE_STARTS)] if period else [p0]
                   for p0, period in zip(t.guess, t.period)]
        per_term.append([np.array(c, dtype=float) for c in cartesian(*options)][:MAX_STARTS])
    return [np.concatenate(c) for c in cartesian(*per_term)][:MAX_STARTS]


def _wrap(term: Term, values: np.ndarray) -> np.ndarray:
    """Phases back into their bounds."""
    period, lower = term.period, term.lower
    return np.where(period > 0, lower + np.mod(values - lower, np.where(period > 0, period, 1.0)), values)
