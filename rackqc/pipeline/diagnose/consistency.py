"""Attribution has to survive its own consistency checks (issue 13, part 3).

An effect the selection concluded must also predict data it was not fitted to: with the other
selected terms kept, adding it must lower the out-of-sample error of its channels (pooled, each in
units of its noise floor²; folds as :func:`position_folds`). One that does not is not plausible —
the likelihood wanted it, but what it follows does not repeat along the rack: typically the CMM's
per-space error or a model-form residual that a per-tooth pattern happens to match. Its
``problems`` say so with the numbers, it is dropped from the selection and the rest refitted.

Out-of-sample error: effect parameters *and* the channel offsets are fitted on one half of the run
and the error is measured on the other; the halves are interleaved blocks of rack position, one
rack pitch wide, each holding both strokes (docs/diagnosis.md, "Out-of-sample error").
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy.special import chdtri

from rackqc.pipeline.diagnose.coloured import CLEAR, ColouredNoise, inflation
from rackqc.pipeline.diagnose.fit import fit_model
from rackqc.pipeline.diagnose.linalg import pseudo_inverse, scaled_rank
from rackqc.pipeline.diagnose.parts import problem_parts
from rackqc.pipeline.diagnose.problem import Problem, Term
from rackqc.pipeline.diagnose.selection import Selection

N_FOLDS = 2
#: Width of a block, in rack pitches.
BLOCK_PITCHES = 1.0


def position_folds(rack_position_mm: np.ndarray, block_mm: float, n_folds: int = N_FOLDS) -> np.ndarray:
    """Fold number of every sample: interleaved blocks of ``block_mm`` along the rack."""
    s = np.asarray(rack_position_mm, dtype=float)
    block = np.floor((s - np.nanmin(s)) / block_mm).astype(int)
    return block % n_folds


def held_out_rms(problem: Problem, terms: Sequence[Term | str], folds: np.ndarray,
                 parts: Sequence[Problem] | None = None) -> dict[str, float]:
    """Per channel (canonical names, channel units): RMS on held-out folds of ``terms`` (Term objects
    or names) and the offsets, fitted on the other folds; each fold scored once. ``parts``: the
    problem restricted to each training half, when the caller fits several models on the same folds."""
    terms = [problem.terms[t] if isinstance(t, str) else t for t in terms]
    parts = parts or training_parts(problem, folds, by_blocks=all(t.linear for t in terms))
    squares = {c: 0.0 for c in problem.channels}
    for k in range(N_FOLDS):
        fit = fit_model(parts[k], terms)
        for c, ch in problem.channels.items():
            test = folds[ch.rows] == k
            predicted = np.full(ch.n, fit.offsets[c])
            for t in terms:
                if c in problem.touched(t):
                    predicted += t.contribution(fit.values[t.name])[c][ch.rows]
            error = (ch.y - predicted)[test]
            squares[c] += float(error @ error)
    return {c: float(np.sqrt(squares[c] / ch.n)) for c, ch in problem.channels.items()}


def training_parts(problem: Problem, folds: np.ndarray, by_blocks: bool = True) -> list[Problem]:
    """The problem on each fold's training half (fold k is held out of part k): from per-block Gram sums
    (linear terms only, as the checks fit them), or (``by_blocks`` false) each half whitened anew, which
    also fits nonlinear terms (``validation.out_of_sample_error``)."""
    if not by_blocks:
        return [problem.restrict(folds != k) for k in range(N_FOLDS)]
    return problem_parts(problem, folds, [[j for j in range(N_FOLDS) if j != k] for k in range(N_FOLDS)])


def out_of_sample_gain(problem: Problem, with_: dict[str, float], without: dict[str, float],
                       channels: Sequence[str]) -> float:
    """Σ over ``channels`` of (RMS without² − RMS with²)/floor²: > 0 when the effect predicts held-out data."""
    return float(sum((without[c] ** 2 - with_[c] ** 2) / problem.channels[c].noise.floor ** 2 for c in channels))


def drop_unpredictive(problem: Problem, selection: Selection, folds: np.ndarray,
                      checked: Callable[[str], bool]) -> Selection:
    """The selection without the selected terms (those ``checked`` says to test) that do not lower the
    out-of-sample error; each dropped one keeps its candidate entry, not selected, with the reason."""
    kept = list(selection.selected)
    notes: dict[str, str] = {}
    # Nonlinear terms by their tangent at the whole run's fit: a check, not a new fit (runout's tangent
    # spans it), and a tenth of the cost; the folds' problems are built once for every model compared.
    tangent = {n: problem.terms[n].linearized(selection.final.values[n]) for n in kept}
    parts = training_parts(problem, folds)
    while True:
        names = [n for n in kept if checked(n)]
        if not names:
            break
        full = held_out_rms(problem, [tangent[m] for m in kept], folds, parts)
        gains = {}
        for n in names:
            without = held_out_rms(problem, [tangent[m] for m in kept if m != n], folds, parts)
            gains[n] = (out_of_sample_gain(problem, full, without, problem.channels_of(n)), without)
        worst = min(gains, key=lambda n: gains[n][0])
        if gains[worst][0] > 0:
            break
        words = ", ".join(f"{c}: {gains[worst][1][c]:.4g} without, {full[c]:.4g} with"
                          for c in problem.channels_of(worst))
        notes[worst] = f"does not lower the out-of-sample error ({words})"
        kept.remove(worst)
    return _without(problem, selection, kept, notes)


def drop_noise_explained(problem: Problem, selection: Selection, coloured: Mapping[str, ColouredNoise],
                         threshold: float, checked: Callable[[str], bool],
                         clear_only: Callable[[str], bool] = lambda name: False) -> Selection:
    """The selection without the terms whose ΔBIC misses ``threshold`` once their Δχ² is weighed under
    the channels' coloured noise (:mod:`rackqc.pipeline.diagnose.coloured`), weakest first. Terms of
    ``clear_only`` are weighed only under noise that is clearly not white (:data:`~rackqc.pipeline.
    diagnose.coloured.CLEAR`)."""
    kept = list(selection.selected)
    notes: dict[str, str] = {}
    tangent = {n: problem.terms[n].linearized(selection.final.values[n]) for n in kept}   # as drop_unpredictive
    while coloured:
        final = fit_model(problem, [tangent[m] for m in kept])
        criteria = {}
        for n in (m for m in kept if checked(m)):
            channels = [c for c in problem.channels_of(n) if c in coloured]
            if not channels:
                continue
            without = fit_model(problem, [tangent[m] for m in kept if m != n])
            contribution = tangent[n].contribution(final.values[n])
            noise = {c: coloured[c] for c in channels if not clear_only(n) or coloured[c].clarity >= CLEAR}
            gain = sum((without.chi2_by_channel[c] - final.chi2_by_channel[c])
                       / (inflation(contribution[c][problem.channels[c].rows], noise[c],
                                    problem.channels[c].noise.sigma_white) if c in noise else 1.0)
                       for c in problem.channels_of(n))
            criteria[n] = -gain + problem.rank(n) * math.log(max(problem.samples(problem.channels_of(n)), 2))
        if not criteria:
            break
        worst = max(criteria, key=criteria.get)
        if criteria[worst] <= threshold:
            break
        words = ", ".join(f"{c}: AR(1) φ {coloured[c].phi:.4g}, σ {coloured[c].sigma:.3g}"
                          + (f"; as slow as φ {coloured[c].slowest[0]:.4g}, σ {coloured[c].slowest[1]:.3g} not ruled out"
                             if coloured[c].slowest else "")
                          for c in problem.channels_of(worst) if c in coloured)
        notes[worst] = (f"explained by coloured sensor noise ({words}): ΔBIC {criteria[worst]:.1f} "
                        "with the noise's slow part weighed")
        kept.remove(worst)
    return _without(problem, selection, kept, notes)


def _without(problem: Problem, selection: Selection, kept: list[str], notes: dict[str, str]) -> Selection:
    """The selection refitted with ``kept``; the dropped ones (``notes``: why) stay as candidates."""
    if not notes:
        return selection
    # From the selection's own solution: the kept terms barely move when one is dropped, and the default
    # spread of starts (4 a phase, every combination of the nonlinear terms) cost a multibody pair ~0.1 s.
    final = fit_model(problem, kept, starts={n: selection.final.fits[n].params for n in kept
                                             if not problem.terms[n].linear})
    candidates = []
    for c in selection.candidates:
        if c.name in notes:
            c = replace(c, selected=False, plausible=False, problems=c.problems + (notes[c.name],))
        elif c.selected:
            fit = final.fits[c.name]
            c = replace(c, params=fit.params, stderr=fit.stderr)
        candidates.append(c)
    order = [c for c in candidates if c.selected] + [c for c in candidates if not c.selected]
    return Selection(tuple(kept), selection.base, final, tuple(order))


#: False-alarm probability of the per-revolution agreement test.
CONSISTENCY_ALPHA = 1e-3
#: How closely a pinion error is asked to repeat from revolution to revolution beyond the fits' own
#: errors: this share of its size (its largest amplitude parameter of that unit in the whole run's
#: fit), added to each revolution's standard errors. Without it the test of a large effect asks the
#: linear effect to match the bench to its noise: a 16.6 µm pitch pattern, hidden alone, was refused
#: for teeth 8.9 ± 0.2 against 7.9 ± 0.2 µm (χ² 41.9 on 12 dof; 10.0 with a 2 % share, 2.5 with 5 %,
#: docs/diagnosis.md "Repeat to within 5 %"), while a runout of 8 µm on one half of the rack and
#: 20 µm on the other stays far beyond it.
REPEAT_SHARE = 0.05


def revolution_segments(rack_position_mm: np.ndarray, travel_per_rev_mm: float) -> np.ndarray:
    """Segment number of every sample: blocks of rack position one pinion revolution wide, each holding
    both strokes (disjoint tooth spaces, so the segments' CMM errors are independent); a last block
    shorter than half a revolution joins its neighbour."""
    s = np.asarray(rack_position_mm, dtype=float)
    lowest = np.nanmin(s)
    count = max(int(np.floor((np.nanmax(s) - lowest) / travel_per_rev_mm + 0.5)), 1)
    return np.minimum(np.floor((s - lowest) / travel_per_rev_mm).astype(int), count - 1)


def segment_disagreement(estimates: Sequence[np.ndarray], covariances: Sequence[np.ndarray]) -> tuple[float, int]:
    """(χ², dof) of the segments' estimates about their inverse-variance mean: Σ (θ_k − θ̄)ᵀ C_k⁺ (θ_k − θ̄),
    dof (K − 1) × the parameters the segments determine."""
    weights = [pseudo_inverse(c) for c in covariances]
    total = pseudo_inverse(sum(weights))
    mean = total @ sum(w @ e for w, e in zip(weights, estimates))
    chi2 = float(sum((e - mean) @ w @ (e - mean) for w, e in zip(weights, estimates)))
    return chi2, (len(estimates) - 1) * min(scaled_rank(c) for c in covariances)


def drop_inconsistent(problem: Problem, selection: Selection, segments: np.ndarray,
                      checked: Callable[[str], bool]) -> Selection:
    """The selection without the selected pinion-locked terms (``checked``) whose amplitude parameters,
    fitted per revolution segment with the other selected terms, disagree beyond their errors
    (χ² of :func:`segment_disagreement` above its :data:`CONSISTENCY_ALPHA` point): a pinion error
    repeats every revolution, so one that does not is something else (a shape along the rack, a model
    error) that a pinion pattern happens to follow in part. Its ``problems`` name the parameter that
    differs most, with the two most different segments' values ± their errors."""
    kept = [n for n in selection.selected]
    names = [n for n in kept if checked(n)]
    if not names:
        return selection
    tangent = {n: problem.terms[n].linearized(selection.final.values[n]) for n in kept}
    parts = problem_parts(problem, segments, [[k] for k in np.unique(segments)])
    fits = [fit_model(part, [tangent[m] for m in kept]) for part in parts]
    notes: dict[str, str] = {}
    for n in names:
        term = problem.terms[n]
        amps = [i for i, p in enumerate(term.parameters) if p.amplitude]
        estimates = [np.array([f.fits[n].params[term.parameters[i].name] for i in amps]) for f in fits]
        own = [f.fits[n].cov[np.ix_(amps, amps)] for f in fits]
        repeat = np.diag(repeat_variance(term, amps, selection.final.fits[n].params))
        chi2, dof = segment_disagreement(estimates, [c + repeat for c in own])
        if dof <= 0 or chi2 <= float(chdtri(dof, CONSISTENCY_ALPHA)):
            continue
        notes[n] = _disagreement_words(n, term, amps, estimates, own, chi2, dof)
    return _without(problem, selection, [n for n in kept if n not in notes], notes)


def repeat_variance(term, amps: Sequence[int], params: Mapping[str, float]) -> np.ndarray:
    """Per amplitude parameter, (REPEAT_SHARE × the effect's size in that parameter's unit)²: what the
    revolutions may differ by beyond their errors (:data:`REPEAT_SHARE`)."""
    units = [term.parameters[i].unit for i in amps]
    size = {u: max(abs(params[term.parameters[i].name]) for i, v in zip(amps, units) if v == u) for u in set(units)}
    return np.array([(REPEAT_SHARE * size[u]) ** 2 for u in units])


def _disagreement_words(name, term, amps, estimates, covariances, chi2, dof) -> str:
    """'pinion_runout's e differs between revolutions: 18 ± 1 um vs 31 ± 1 um (χ² 120 on 3 dof)'."""
    values = np.array(estimates)
    errors = np.sqrt(np.array([np.clip(np.diag(c), 0, None) for c in covariances]))
    spread = (values.max(axis=0) - values.min(axis=0)) / np.maximum(errors.mean(axis=0), 1e-300)
    j = int(np.argmax(spread))
    lo, hi = int(np.argmin(values[:, j])), int(np.argmax(values[:, j]))
    p = term.parameters[amps[j]]
    return (f"{name}'s {p.name} differs between revolutions: {values[lo, j]:.3g} ± {errors[lo, j]:.2g} {p.unit} "
            f"vs {values[hi, j]:.3g} ± {errors[hi, j]:.2g} {p.unit} (χ² {chi2:.1f} on {dof} dof, "
            f"{REPEAT_SHARE:.0%} of its size allowed beside the errors): a pinion error repeats every revolution")
