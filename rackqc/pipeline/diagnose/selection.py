"""Which candidate effects the residual needs: forward selection by BIC, with plausibility.

Step by step, every remaining candidate is fitted jointly with the effects
already selected; its criterion is

    ΔBIC = −Δχ² + k · ln n

with Δχ² the drop of the GLS χ² it brings, k its number of identifiable
parameters and n the number of samples of the channel(s) it touches. The
best plausible candidate joins if ΔBIC ≤ :data:`DELTA_BIC_THRESHOLD` (−10,
"very strong" on the Kass–Raftery scale); selection stops when none does.
A residual at its noise floor stops it by the same rule: there no candidate
gains more than noise, χ²_k ≪ k ln n + 10. (A separate "χ² at its expectation"
stop is not used: σ_w is known to about 2 %, i.e. ±4 % in χ², more than a
small real effect's share.)

While candidates are screened, the nonlinear effects already selected enter by
their tangent at the current fit (exact to second order, and exact for an
effect like runout whose tangent spans the effect); the model a candidate
joins is then refitted exactly. A nonlinear candidate is itself screened by its
tangent at its last exact fit once that fit was plausible (refitted exactly when
its tangent's solution is not the term's: :func:`linearization_error`). When the best candidate's exact refit
fails, the next passing one is checked.

Plausible: every parameter inside its bounds and none pinned at one (phases
excepted: they wrap), and the amplitude significantly nonzero: the Wald χ² of
the amplitude parameters jointly (a per-tooth pattern as a whole) above its
0.1 % point.

Confirmed: at the end, each selected effect must still pass the same rule with
the CMM scatter σ_s profiled under "with it" and "without it"
(:mod:`rackqc.pipeline.diagnose.confirm`); one that does not is dropped, weakest
first, with a note in its ``problems``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

# chdtri(df, p): the chi-square value exceeded with probability p (scipy.stats.chi2.isf(p, df)),
# from scipy.special: scipy.stats costs a command 0.3 s of imports.
from scipy.special import chdtri

from rackqc.pipeline.diagnose.confirm import profiled_criterion
from rackqc.pipeline.diagnose.fit import ModelFit, TermFit, fit_model, model_residuals
from rackqc.pipeline.diagnose.linalg import pseudo_inverse_and_rank
from rackqc.pipeline.diagnose.problem import Problem

DELTA_BIC_THRESHOLD = -10.0
#: A parameter within this fraction of its range from a bound is pinned there.
PIN_FRACTION = 1e-3
#: False-alarm probability of the amplitude test.
AMPLITUDE_ALPHA = 1e-3


@dataclass(frozen=True)
class Candidate:
    """One candidate effect as the selection last saw it.

    criterion: ΔBIC when added (negative: the data want it). explained_fraction:
    share of the residual's structure it removes, (RSS0 − RSS1)/(RSS0 − noise),
    over its channels each in units of its noise floor², clipped to [0, 1];
    ``explained_by_channel`` the same per channel. params/stderr: from the final
    model for a selected effect, else from its last trial fit. k: identifiable
    parameters; units: parameter -> unit; amplitudes: the amplitude parameters.
    """

    name: str
    channels: tuple[str, ...]
    criterion: float
    explained_fraction: float
    explained_by_channel: dict[str, float]
    params: dict[str, float]
    stderr: dict[str, float]
    plausible: bool
    problems: tuple[str, ...] = ()
    selected: bool = False
    step: int = 0
    k: int = 0
    units: dict[str, str] = field(default_factory=dict)
    amplitudes: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class Selection:
    """Result of :func:`forward_select`: selected names in order, the base and final fits, all candidates."""

    selected: tuple[str, ...]
    base: ModelFit
    final: ModelFit
    candidates: tuple[Candidate, ...] = field(default_factory=tuple)


def forward_select(problem: Problem, names: list[str] | None = None, threshold: float = DELTA_BIC_THRESHOLD,
                   order: Callable[[list[Candidate]], list[Candidate]] | None = None) -> Selection:
    """Forward selection of the candidate terms ``names`` (default: all terms of the problem).

    order: the passing candidates of a step -> the order they are tried in (default: by ΔBIC, best
    first); it decides which one joins, not whether one passes (the diagnosis' model-form terms
    yield to a physical effect that explains as much, ``diagnosis.physics_first``).
    """
    remaining = list(problem.terms if names is None else names)
    base = current = fit_model(problem, [])
    selected: list[str] = []
    seen: dict[str, Candidate] = {}
    warm: dict[str, dict[str, float]] = {}
    steady: set[str] = set()          # nonlinear candidates screened by their tangent at warm[name]
    step = 0
    while remaining:
        step += 1
        # The selected terms as the screening sees them: nonlinear ones by their tangent at the current fit.
        fixed = [problem.terms[n].linearized(current.values[n]) for n in selected]
        trials, by_tangent = {}, set()
        for name in remaining:
            term = problem.terms[name]
            if name in steady:
                # A nonlinear candidate whose last exact fit was plausible is screened by its tangent there
                # (a linear fit, ~1 ms against ~5 ms): exact for a runout (its tangent spans sine and
                # cosine), second order in the step for a position shift; the one that joins is refitted
                # exactly below. A plausible amplitude is significant, so the tangent is not degenerate.
                trials[name] = fit_model(problem, fixed + [term.linearized(_vector(term, warm[name]))])
                by_tangent.add(name)
                gain = current.chi2 - trials[name].chi2
                if gain < 0 or linearization_error(problem, trials[name], name) > max(TANGENT_TOLERANCE,
                                                                                     TANGENT_SHARE * gain):
                    # The tangent's solution is too far from its point (worse than no term, or its χ² and
                    # parameters are not the term's there: a runout whose phase turned 90° reads as
                    # e·cos 90° ≈ 0, not significant), so the term is fitted exactly again from its last fit.
                    steady.discard(name)
                    by_tangent.discard(name)
            if name not in by_tangent:
                trials[name] = fit_model(problem, fixed + [term], starts=_warm(problem, [name], warm))
            seen[name] = _candidate(problem, name, current, trials[name], step)
            if not term.linear and name not in by_tangent:
                warm[name] = trials[name].fits[name].params
                steady.discard(name)
                if seen[name].plausible:
                    steady.add(name)
        passing = [seen[n] for n in remaining if seen[n].plausible and seen[n].criterion <= threshold]
        if not passing:
            break
        # Best first; one whose exact refit fails (a gain the tangents kept inside its bounds goes to
        # one) is out of this step, and the next passing candidate is checked: it used to end the
        # selection, which left every other passing effect out (a runout at ΔBIC −10,000 on the
        # multibody baseline's residual behind a roll gain pinned at −1).
        joined = None
        for best in (order(passing) if order else sorted(passing, key=lambda c: c.criterion)):
            names_now = selected + [best.name]
            # The screening fit is exact unless a selected term entered by its tangent.
            exact = trials[best.name] if all(f.tangent_of is None for f in fixed) and best.name not in by_tangent else \
                fit_model(problem, names_now, starts=_warm(problem, names_now, warm))
            checked = _candidate(problem, best.name, current, exact, step)
            seen[best.name] = checked
            if checked.plausible and checked.criterion <= threshold:
                joined = best.name, names_now, exact
                break
        if joined is None:
            break
        best_name, names_now, exact = joined
        selected, current = names_now, exact
        remaining.remove(best_name)
        for n in selected:
            if not problem.terms[n].linear:
                warm[n] = current.fits[n].params
    selected, current = _confirm(problem, selected, current, seen, threshold, warm)
    for name in selected:
        seen[name] = _as_selected(problem, seen[name], current)
    order = [seen[n] for n in selected] + sorted((seen[n] for n in seen if n not in selected),
                                                 key=lambda c: c.criterion)
    return Selection(tuple(selected), base, current, tuple(order))


def _confirm(problem: Problem, selected: list[str], current: ModelFit, seen: dict, threshold: float,
             warm: dict) -> tuple[list[str], ModelFit]:
    """Drop, weakest first, the selected terms that fail with σ_s profiled (confirm.py), refitting each time."""
    while selected:
        criteria = {n: profiled_criterion(problem, n, current) for n in selected}
        worst = max(criteria, key=criteria.get)
        if criteria[worst] <= threshold:
            break
        note = f"not confirmed with the CMM scatter profiled under both hypotheses: ΔBIC {criteria[worst]:.1f}"
        seen[worst] = replace(seen[worst], problems=seen[worst].problems + (note,))
        selected = [n for n in selected if n != worst]
        current = fit_model(problem, selected, starts=_warm(problem, selected, warm))
    return selected, current


#: A tangent screening fit stands for the exact one when the χ² with every term evaluated exactly at its
#: parameters is within this much of its own (units of χ²), or within TANGENT_SHARE of what it gains.
TANGENT_TOLERANCE = 1.0
TANGENT_SHARE = 0.01


def linearization_error(problem: Problem, trial: ModelFit, name: str) -> float:
    """χ² of ``trial``'s parameters with every term evaluated exactly, minus the trial's own χ² (its
    nonlinear terms by their tangents), over the channels ``name`` touches."""
    channels = problem.channels_of(name)
    exact = model_residuals(problem, trial, channels)
    return sum(float(w @ w) for w in (problem.channels[c].whitener.whiten(exact[c]) for c in channels)) \
        - sum(trial.chi2_by_channel[c] for c in channels)


def _vector(term, params: dict[str, float]) -> np.ndarray:
    return np.array([params[n] for n in term.names], dtype=float)


def _warm(problem: Problem, names: list[str], warm: dict) -> dict:
    return {n: warm[n] for n in names if n in warm and not problem.terms[n].linear}


def with_term(problem: Problem, selection: Selection, name: str, fit: ModelFit,
              criterion: float) -> Selection | None:
    """``selection`` with the term ``name`` joined after the fact, or None when it is not plausible.

    fit: the joint fit of ``selection.selected`` and ``name``; criterion: the ΔBIC the caller judged
    it by (a second look under another test, e.g. model_form.profiled_gains). Every selected
    candidate then carries its parameters from that joint fit, as forward_select's own do.
    """
    candidate = _candidate(problem, name, selection.final, fit, len(selection.selected) + 1)
    if not candidate.plausible:
        return None
    joined = replace(_as_selected(problem, candidate, fit), criterion=criterion)
    chosen = [_as_selected(problem, c, fit) for c in selection.candidates if c.selected]
    rest = [c for c in selection.candidates if not c.selected and c.name != name]
    return Selection((*selection.selected, name), selection.base, fit, (*chosen, joined, *rest))


def _candidate(problem: Problem, name: str, before: ModelFit, after: ModelFit, step: int) -> Candidate:
    channels = problem.channels_of(name)
    k = problem.rank(name)
    criterion = -(before.chi2 - after.chi2) + k * math.log(max(problem.samples(channels), 2))
    total, by_channel = explained(problem, channels, before, after)
    fit = after.fits[name]
    problems = plausibility_problems(problem, name, fit)
    term = problem.terms[name]
    return Candidate(name, channels, float(criterion), total, by_channel, fit.params, fit.stderr,
                     not problems, tuple(problems), step=step, k=k, units={p.name: p.unit for p in term.parameters},
                     amplitudes=tuple(p.name for p in term.parameters if p.amplitude))


def _as_selected(problem: Problem, candidate: Candidate, final: ModelFit) -> Candidate:
    fit = final.fits[candidate.name]
    problems = plausibility_problems(problem, candidate.name, fit)
    return replace(candidate, params=fit.params, stderr=fit.stderr, plausible=not problems,
                   problems=tuple(problems), selected=True)


def explained(problem: Problem, channels, before: ModelFit, after: ModelFit) -> tuple[float, dict[str, float]]:
    """(RSS0 − RSS1) / (RSS0 − noise part), channels pooled in units of their floor², and per channel.

    The noise part is n·floor²; the structure RSS0 − noise is taken as at least 3·√(2n) floor².
    """
    gained = structure = 0.0
    by_channel = {}
    for c in channels:
        ch = problem.channels[c]
        floor2 = ch.noise.floor ** 2
        g = (before.rss(c) - after.rss(c)) / floor2
        # Structure no larger than the noise part's own scatter (3 σ of a χ²_n) counts as that scatter,
        # so a fraction of almost nothing does not read as "all of it".
        s = max(before.rss(c) / floor2 - ch.n, 3.0 * math.sqrt(2.0 * ch.n))
        by_channel[c] = float(np.clip(g / s, 0.0, 1.0))
        gained += g
        structure += s
    return (float(np.clip(gained / structure, 0.0, 1.0)) if structure > 0 else 0.0), by_channel


def plausibility_problems(problem: Problem, name: str, fit: TermFit) -> list[str]:
    """Why a fitted effect is not plausible (empty: it is)."""
    term = problem.terms[name]
    params = fit.params
    out = []
    for p, period in zip(term.parameters, term.period):
        v = params[p.name]
        if period:
            continue
        margin = PIN_FRACTION * (p.upper - p.lower)
        if not (p.lower + margin < v < p.upper - margin):
            out.append(f"{p.name} = {v:.4g} {p.unit} is at its bound [{p.lower:g}, {p.upper:g}]")
    amps = [i for i, p in enumerate(term.parameters) if p.amplitude]
    if amps:
        a = np.array([fit.params[term.parameters[i].name] for i in amps])
        cov = fit.cov[np.ix_(amps, amps)]
        inverse, df = pseudo_inverse_and_rank(cov) if cov.size else (cov, 0)
        wald = float(a @ inverse @ a) if df else (math.inf if np.any(a) else 0.0)
        critical = float(chdtri(max(df, 1), AMPLITUDE_ALPHA))
        if not wald > critical:
            out.append(f"amplitude not significant (Wald χ² = {wald:.3g} ≤ {critical:.3g}, {df} dof)")
    return out
