"""Diagnose one bench run: which known effects the residual needs, and what is left.

``diagnose`` chains pure steps: residuals -> noise models -> candidate terms
-> forward selection -> unexplained structure, and returns a frozen
:class:`Diagnosis` whose :meth:`~Diagnosis.to_json` is the stored report.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, replace
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
from threadpoolctl import threadpool_limits

from rackqc.domain.channels import SHORT_NAMES, channel
from rackqc.domain.kinematics import Kinematics, mesh_phase
from rackqc.domain.product import Product
from rackqc.effects.base import EffectContext
from rackqc.effects.builtin import BUILTIN_EFFECTS
from rackqc.effects.pinion_locked import PinionLockedEffect
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.prediction import Prediction
from rackqc.pipeline.diagnose.candidates import EffectSpec, resolve_effects
from rackqc.pipeline.diagnose.cmm import expected_space_sigma
from rackqc.pipeline.diagnose.coloured import ColouredNoise, estimate_coloured
from rackqc.pipeline.diagnose.consistency import (
    BLOCK_PITCHES,
    drop_inconsistent,
    drop_noise_explained,
    drop_unpredictive,
    position_folds,
    revolution_segments,
)
from rackqc.pipeline.diagnose.fit import model_residuals
from rackqc.pipeline.diagnose.floor import Floor, refine_floor
from rackqc.pipeline.diagnose.model_form import CHANNELS as MODEL_FORM_CHANNELS
from rackqc.pipeline.diagnose.model_form import (
    describe,
    rack_gain_dilution,
    is_model_form,
    model_form_terms,
    profiled_gains,
    shifted_along_stroke,
)
from rackqc.pipeline.diagnose.problem import Problem, build_problem
from rackqc.pipeline.diagnose.residuals import raw_residuals, remove_offset, rms
from rackqc.pipeline.diagnose.rundata import UNITS, RunData
from rackqc.pipeline.diagnose.selection import DELTA_BIC_THRESHOLD, Candidate, Selection, forward_select
from rackqc.pipeline.diagnose.structure import Structure, describe_structure

#: A channel is structured when its residual RMS exceeds the noise floor by this factor.
STRUCTURE_MARGIN = 1.25
SHORT_TO_CANONICAL = {short: name for name, short in SHORT_NAMES.items()}


@dataclass(frozen=True)
class ChannelReport:
    """One channel: residual RMS after the file offset, its noise floor, and whether it holds structure.

    rms_after: RMS left after the effects concluded missing. sensor_noise,
    space_noise: the two parts of the floor (docs/diagnosis.md). space_noise_run: σ_s the run
    shows; space_noise_cmm: σ_s the CMM's stated uncertainty explains (NaN for channels the CMM
    report does not reach); space_noise is the run's unless it is significantly beyond the CMM's,
    then the CMM's, and the excess is reported under ``unexplained`` (domain ``space_scatter``).
    """

    channel: str
    unit: str
    rms_residual: float
    noise_floor: float
    structured: bool
    rms_after: float
    sensor_noise: float
    space_noise: float
    n_samples: int
    space_noise_run: float = float("nan")
    space_noise_cmm: float = float("nan")


@dataclass(frozen=True, eq=False)
class Diagnosis:
    """The diagnosis of one bench run (see :meth:`to_dict` for the stored form).

    mesh_phase: :func:`~rackqc.domain.kinematics.mesh_phase` of the run; below
    about 0.05 a per-tooth pinion pattern cannot be told from CMM scatter.
    note: why nothing could be diagnosed, when no channel has a residual.
    gains: per channel (canonical name) the constant gain g the run reads, measured ≈ (1 + g) ×
    prediction, and its standard error, concluded or not: one run's is 1-4 σ for a baseline 5-10 %
    off, its station's runs together show it (:func:`~rackqc.pipeline.diagnose.population.gain_warnings`).
    """

    gear_set: str
    model: str
    test: str
    channels: tuple[ChannelReport, ...]
    candidates: tuple[Candidate, ...]
    missing: tuple[str, ...]
    unexplained: tuple[Structure, ...]
    meta: Mapping[str, str] = field(default_factory=dict)
    threshold: float = DELTA_BIC_THRESHOLD
    mesh_phase: float = float("nan")
    note: str = ""
    gains: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The report as JSON-ready data: ``gear_set``, ``model``, ``channels`` (by short name),
        ``candidates``, ``missing``, ``unexplained``, and ``test``, ``meta``, ``method``, ``gains``
        ({short name: {"g", "stderr"}}; not in the ``--json`` contract, rackqc.read.explain.contract)."""
        return {
            "gear_set": self.gear_set, "model": self.model, "test": self.test, "meta": dict(self.meta),
            "method": {"criterion": "delta_bic", "threshold": self.threshold, "structure_margin": STRUCTURE_MARGIN},
            "mesh_phase": _clean(self.mesh_phase), "note": self.note,
            "channels": {SHORT_NAMES[c.channel]: _clean(asdict(c) | {"channel": SHORT_NAMES[c.channel]})
                         for c in self.channels},
            "candidates": [_candidate_dict(c) for c in self.candidates],
            "missing": list(self.missing),
            "unexplained": [_clean({"channel": SHORT_NAMES[s.channel], "description": s.description,
                                    "fraction_of_residual": s.fraction_of_residual, "domain": s.domain,
                                    "detail": s.detail}) for s in self.unexplained],
            "gains": {SHORT_NAMES[c]: _clean({"g": g, "stderr": se}) for c, (g, se) in self.gains.items()},
        }

    def to_json(self, **kwargs) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), ensure_ascii=False, **kwargs)

    @classmethod
    def from_json(cls, data: str | Mapping) -> "Diagnosis":
        """The Diagnosis back from :meth:`to_json` text (or :meth:`to_dict` data)."""
        d = json.loads(data) if isinstance(data, str) else data
        channels = tuple(ChannelReport(**({f: float("nan") if x is None else x for f, x in v.items()}
                                          | {"channel": SHORT_TO_CANONICAL[k]})) for k, v in d["channels"].items())
        candidates = tuple(Candidate(
            name=c["effect"], channels=tuple(SHORT_TO_CANONICAL[x] for x in c["channels"]),
            criterion=c["criterion"], explained_fraction=c["explained_fraction"],
            explained_by_channel={SHORT_TO_CANONICAL[k]: v for k, v in c["explained_by_channel"].items()},
            params=c["params"], stderr=c["stderr"], plausible=c["plausible"], problems=tuple(c["problems"]),
            selected=c["selected"], step=c["step"], k=c["k"], units=c.get("units", {}),
            amplitudes=tuple(c.get("amplitude_params", ()))) for c in d["candidates"])
        unexplained = tuple(Structure(SHORT_TO_CANONICAL[u["channel"]], u["domain"], u["description"],
                                      u["fraction_of_residual"], u.get("detail", {})) for u in d["unexplained"])
        gains = {SHORT_TO_CANONICAL[k]: (float("nan") if v["g"] is None else v["g"],
                                         float("nan") if v["stderr"] is None else v["stderr"])
                 for k, v in d.get("gains", {}).items()}
        return cls(d["gear_set"], d["model"], d.get("test", ""), channels, candidates, tuple(d["missing"]),
                   unexplained, d.get("meta", {}), d.get("method", {}).get("threshold", DELTA_BIC_THRESHOLD),
                   d.get("mesh_phase") if d.get("mesh_phase") is not None else float("nan"), d.get("note", ""),
                   gains)


def diagnose(run_data: RunData, product: Product, rack: RackGeometry,
             baseline_prediction: Prediction | Mapping[str, np.ndarray],
             effects: Iterable[EffectSpec] | None = None, *, model: str = "analytical",
             threshold: float = DELTA_BIC_THRESHOLD,
             plugins: Sequence[str | os.PathLike] | None = None,
             cmm_uncertainty: Mapping[str, float] | None = None,
             other_prediction: Prediction | Mapping[str, np.ndarray] | None = None,
             other_model: str = "multibody") -> Diagnosis:
    """Diagnose one run against candidate effects (default: every registered effect).

    run_data: from :func:`~rackqc.pipeline.diagnose.rundata.from_bench_run`.
    rack: the CMM geometry the baseline was computed from (its tooth-space
    positions carry the CMM-scatter part of the noise model).
    baseline_prediction: the model's prediction on ``run_data.kinematics``.
    model: name of the baseline model, for the report.
    cmm_uncertainty: U (k = 2) per characteristic kind of the CMM that measured ``rack``
    (:meth:`rackqc.config.Settings.cmm_uncertainty`; default :data:`rackqc.config.CMM_UNCERTAINTY`).

    other_prediction: another model's prediction of the same samples (``other_model``, e.g. the multibody
    one beside an analytical baseline): their difference then competes as a model-form term.

    Runs on one BLAS thread, wherever it is called: a fit's last digits follow the thread count, so
    the stored diagnosis (a pool's worker or the stage's own process), ``rackqc diagnose`` and the
    pages give the same numbers for the same run.
    """
    with threadpool_limits(1):
        other = None if other_prediction is None else (other_model, _channels(other_prediction))
        return _diagnose(run_data, product, rack, baseline_prediction, effects, model, threshold, plugins,
                         cmm_uncertainty, other)


def _diagnose(run_data: RunData, product: Product, rack: RackGeometry,
              baseline_prediction: Prediction | Mapping[str, np.ndarray], effects: Iterable[EffectSpec] | None,
              model: str, threshold: float, plugins: Sequence[str | os.PathLike] | None,
              cmm_uncertainty: Mapping[str, float] | None,
              other: tuple[str, Mapping[str, np.ndarray]] | None = None) -> Diagnosis:
    expected = expected_space_sigma(product, rack, cmm_uncertainty)
    dilution = rack_gain_dilution(product, rack, expected)
    problem = prepare(run_data, product, rack, baseline_prediction, effects, plugins, model_form=True, other=other,
                      dilution=dilution)
    selection = forward_select(problem, threshold=threshold, order=physics_first(problem))
    shift = frame_shift(selection)
    # A frame shift moves every channel the CMM reaches by the same δ; when another channel's own δ
    # excludes it, the shift is one channel's model form (the multibody roll's), and moving the run's
    # positions would put the noise model and the catalogue effects off the CMM's true frame.
    contradiction = None if shift is None else shift_contradiction(selection, shift)
    shift_findings: tuple[Structure, ...] = ()
    if shift is not None and contradiction is None:
        # The bench's position frame is off the CMM's: the rack's per-space scatter reaches the bench at
        # the shifted positions too, so the whole diagnosis is made again in the CMM's frame (a noise model
        # left in the bench's frame holds a per-space slope pattern a pinion pattern half follows).
        shift_findings = model_form_findings(problem, selection, lambda name: _kind(name) == "position_shift")
        moved, baseline_prediction = in_cmm_frame(run_data, _channels(baseline_prediction), shift)
        other = None if other is None else (other[0], in_cmm_frame(run_data, other[1], shift)[1])
        run_data = moved
        problem = prepare(run_data, product, rack, baseline_prediction, effects, plugins, model_form=True, other=other,
                          dilution=dilution)
        selection = forward_select(problem, threshold=threshold, order=physics_first(problem))
    selection = profiled_gains(problem, selection, threshold)
    # A pinion-locked term that differs between revolutions is told so first: that names what is wrong
    # with it (the size changes along the rack), where the out-of-sample check only says it fails.
    segments = revolution_segments(run_data.kinematics.rack_position_mm, product.travel_per_rev_mm)
    selection = drop_inconsistent(problem, selection, segments, lambda name: pinion_locked(problem, name))
    folds = position_folds(run_data.kinematics.rack_position_mm, BLOCK_PITCHES * product.transverse_pitch_mm)
    selection = drop_unpredictive(problem, selection, folds, lambda name: not is_model_form(name))
    selection = weigh_coloured_noise(problem, selection, run_data.kinematics, threshold)
    remaining = model_residuals(problem, selection.final)
    floors = refine_floor(problem, selection.final, remaining, run_data.kinematics, product, threshold,
                          expected, _channels(baseline_prediction), rack.position_mm)
    channels = channel_reports(problem, remaining, floors)
    unexplained = unexplained_structure(problem, selection, remaining, floors, run_data.kinematics, product, rack)
    missing = tuple(c.name for c in selection.candidates if c.selected and c.plausible and not is_model_form(c.name))
    unexplained = tuple(sorted(shift_findings + model_form_findings(problem, selection, contradiction=contradiction)
                               + unexplained,
                               key=_report_order))
    kin = run_data.kinematics
    phase = mesh_phase(kin.pinion_angle_deg, kin.rack_position_mm, rack.position_mm, product.pinion.teeth)
    note = "" if problem.channels else (
        "nothing to compare: the baseline has no value on this run"
        + (f" (the rack geometry misses spaces {rack.missing_spaces()})" if rack.missing_spaces() else ""))
    candidates = tuple(c for c in selection.candidates if not is_model_form(c.name))
    gains = {c.channels[0]: (c.params["g"], c.stderr.get("g", float("nan")))
             for c in selection.candidates if _kind(c.name) == "gain" and "g" in c.params}
    return Diagnosis(run_data.gear_set, model, run_data.test, channels, candidates, missing,
                     unexplained, dict(run_data.meta), threshold, phase, note, gains)


def prepare(run_data: RunData, product: Product, rack: RackGeometry,
            baseline_prediction: Prediction | Mapping[str, np.ndarray],
            effects: Iterable[EffectSpec] | None = None,
            plugins: Sequence[str | os.PathLike] | None = None, model_form: bool = False,
            other: tuple[str, Mapping[str, np.ndarray]] | None = None,
            dilution: Mapping[str, float] | None = None) -> Problem:
    """The run's diagnosis problem: residual channels, their noise models, candidate terms
    (with ``model_form``, also the generic terms of :mod:`~rackqc.pipeline.diagnose.model_form`;
    ``other``: (model name, its prediction) for the difference of the two as such a term;
    ``dilution``: per channel λ of the constant gain's correction of regression dilution,
    :func:`~rackqc.pipeline.diagnose.model_form.rack_gain_dilution`; none: uncorrected)."""
    predicted = _channels(baseline_prediction)
    ctx = EffectContext(run_data.kinematics, product, rack, predicted)
    candidates = resolve_effects(effects, product, plugins)
    if model_form:
        candidates += model_form_terms(predicted, other[1] if other else None, other[0] if other else "", dilution)
    return build_problem(raw_residuals(run_data, predicted), ctx, candidates)


def weigh_coloured_noise(problem: Problem, selection: Selection, kin: Kinematics, threshold: float) -> Selection:
    """The selection without the terms the channels' coloured noise explains, the noise estimated again
    from the residual each time terms are dropped, until none is.

    The noise is read from the residual after the selected terms, and slow terms take part of a slow
    noise with them: a gain in time and a friction selected beside a "thermal drift" on a clean run
    left AR(1) φ 0.985 of 0.21 µm to be seen where the residual without them shows φ 0.999 of 0.44 µm,
    and the drift, weighed under the lighter noise, was concluded (3 of 50 clean gear sets under
    φ 0.999 of 0.4 µm, docs/diagnosis.md "Noise read again"). Once those terms are dropped as noise,
    their share is noise and is read as such. It never brings a term back."""
    while True:
        coloured = coloured_noise(problem, model_residuals(problem, selection.final), kin)
        # Every term but the constant gain (see UNWEIGHED_FORMS): coloured noise mimics model forms too;
        # these only under noise that is clearly coloured (coloured.CLEAR).
        weighed = drop_noise_explained(problem, selection, coloured, threshold,
                                       lambda name: _kind(name) not in UNWEIGHED_FORMS, is_model_form)
        if weighed.selected == selection.selected:
            return weighed
        selection = weighed


def coloured_noise(problem: Problem, remaining: Mapping[str, np.ndarray], kin: Kinematics) -> dict[str, ColouredNoise]:
    """Per channel, the AR(1) sensor noise the residual after the selected terms shows (none: left out)."""
    out = {}
    for name, ch in problem.channels.items():
        found = estimate_coloured(remaining[name], kin.rack_position_mm[ch.rows], kin.direction[ch.rows],
                                  ch.noise.sigma_white, sample=ch.rows)
        if found:
            out[name] = found
    return out


def _channels(prediction: Prediction | Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    return prediction.channels() if isinstance(prediction, Prediction) else dict(prediction)


def channel_reports(problem: Problem, remaining: Mapping[str, np.ndarray],
                    floors: Mapping[str, Floor]) -> tuple[ChannelReport, ...]:
    """Per channel: RMS after the file offset, noise floor, structured or not, RMS after the missing effects."""
    out = []
    for name, ch in problem.channels.items():
        noise = floors[name].noise
        value = rms(remove_offset(ch.y)[0])
        out.append(ChannelReport(name, UNITS[name], value, noise.floor, bool(value > STRUCTURE_MARGIN * noise.floor),
                                 rms(remaining[name]), noise.sigma_white, noise.sigma_space, ch.n,
                                 floors[name].sigma_space_run, floors[name].sigma_space_cmm))
    return tuple(out)


def unexplained_structure(problem: Problem, selection: Selection, remaining: Mapping[str, np.ndarray],
                          floors: Mapping[str, Floor], kin: Kinematics, product: Product,
                          rack: RackGeometry) -> tuple[Structure, ...]:
    """Structure left after the selected effects, in every channel still above its noise floor
    (RMS beyond the margin, or a generic block still significant)."""
    out = []
    for name, ch in problem.channels.items():
        floor = floors[name]
        if floor.excess:
            out.append(excess_structure(name, floor, remaining[name]))
        if not (rms(remaining[name]) > STRUCTURE_MARGIN * floor.noise.floor or floor.structured_blocks
                or floor.excess):
            continue
        used = [n for n in selection.selected if name in problem.channels_of(n)]
        effects = [n for n in used if not is_model_form(n)]
        forms = [problem.terms[n].effect.kind.replace("_", " ") for n in used if is_model_form(n)]
        label = SHORT_NAMES[name] + (f" (left after {', '.join(effects)}" if effects
                                     else " (no candidate effect explains it") \
            + (f"; after the model form's {', '.join(forms)})" if forms else ")")
        sub = Kinematics(*(np.asarray(a)[ch.rows] for a in (kin.time_s, kin.rack_position_mm, kin.direction,
                                                              kin.pinion_angle_deg)))
        out += describe_structure(name, label, UNITS[name], remaining[name], sub, floor.noise,
                                  product, rack.position_mm)
    return tuple(sorted(out, key=_report_order))


def _report_order(s: Structure) -> tuple:
    """Largest share first; the floor test's finding last: it says the spaces hold more than the CMM
    explains, the domains say what shape that has (a vibration inflates the per-space estimate too)."""
    return s.domain == "space_scatter", -s.fraction_of_residual


#: The catalogue's effect classes (a per-tooth effect's instance is of a subclass built for its pinion).
BUILTIN_CLASSES = tuple(BUILTIN_EFFECTS.values())
#: A model-form term yields to a physical effect unless its ΔBIC is better by this much, and to a
#: plug-in unless it explains more χ² by this much (:func:`physics_first`).
MODEL_FORM_HANDICAP = 10.0


def physics_first(problem: Problem) -> Callable[[list[Candidate]], list[Candidate]]:
    """The order a step's passing candidates are tried in (``forward_select``'s ``order``).

    By ΔBIC, a model-form term's handicapped by :data:`MODEL_FORM_HANDICAP`. And when a model-form
    term comes first, a plug-in on one of its channels whose χ² gain is within the handicap of the
    term's goes before it, whatever its number of parameters: a plug-in that writes the same shape
    down as physics (a gain with its own constant part, which the bench does not use) is the answer
    the engineer wrote it for, and its unused parameter's ln n of ΔBIC (8.7 at 6,000 samples) must not
    hand the finding to the generic term. The built-in effects keep the ΔBIC: the catalogue is what
    a slightly wrong baseline must not be blamed on (docs/diagnosis.md, "Model form").
    """
    def chi2_gain(c: Candidate) -> float:
        return c.k * math.log(max(problem.samples(c.channels), 2)) - c.criterion

    def order(passing: list[Candidate]) -> list[Candidate]:
        ranked = sorted(passing, key=lambda c: c.criterion + (MODEL_FORM_HANDICAP if is_model_form(c.name) else 0.0))
        if ranked and is_model_form(ranked[0].name):
            first = ranked[0]
            rivals = [c for c in ranked if is_plugin(problem, c.name) and set(c.channels) & set(first.channels)
                      and chi2_gain(c) >= chi2_gain(first) - MODEL_FORM_HANDICAP]
            if rivals:
                ranked.remove(rivals[0])
                ranked.insert(0, rivals[0])
        return ranked

    return order


def is_plugin(problem: Problem, name: str) -> bool:
    """Whether the term is an effect of a plug-in: neither built in nor a model-form term."""
    return not is_model_form(name) and not isinstance(problem.terms[name].effect, BUILTIN_CLASSES)


def model_form_findings(problem: Problem, selection: Selection,
                        which: Callable[[str], bool] = lambda name: True,
                        contradiction: Contradiction | None = None) -> tuple[Structure, ...]:
    """The selected model-form terms (those ``which`` names), in words, under ``unexplained``
    (domain ``model_form``); a ``position_shift`` that ``contradiction`` refuses as a frame shift is
    worded as its channel's own offset (:func:`channel_shift_words`)."""
    out = []
    for c in selection.candidates:
        if c.selected and c.plausible and is_model_form(c.name) and which(c.name):
            term = problem.terms[c.name].effect
            detail = {"term": term.kind, "params": dict(c.params), "stderr": dict(c.stderr), "criterion": c.criterion}
            if contradiction is not None and term.kind == "position_shift":
                text = channel_shift_words(term.channel, c.params["delta"], c.explained_fraction, contradiction)
                detail["frame_contradicted_by"] = {"channel": SHORT_NAMES[contradiction.channel],
                                                   "delta": contradiction.delta_mm,
                                                   "stderr": contradiction.stderr_mm}
            else:
                text = describe(term, c.params, c.explained_fraction)
            out.append(Structure(term.channel, "model_form", text, c.explained_fraction, detail))
    return tuple(out)


def pinion_locked(problem: Problem, name: str) -> bool:
    """Whether the term is a pinion-locked effect (it must repeat every revolution)."""
    return isinstance(problem.terms[name].effect, PinionLockedEffect)


#: The model-form kinds not weighed under the coloured noise as every other term is. AR(1) yoke noise
#: was read as a gain varying in time or along the stroke on 1-12 of 20 clean gear sets, and fast
#: noise (φ 0.9, 10 samples) as a within-space engagement shape or a position shift on 3 of 19, while
#: only the catalogue effects were weighed (docs/diagnosis.md, "Coloured noise and the model form").
#: The constant gain is not: its signal is the per-space values, which a chance coloured reading of
#: white noise (one run in ten, coloured.WHITE_MISFIT_SHARE) weighs as slow, and a +30 % gain was then
#: missed on one gear set more of 8.
UNWEIGHED_FORMS = ("gain",)


def _kind(name: str) -> str:
    return name.split(":")[1] if is_model_form(name) else ""


def frame_shift(selection: Selection) -> float | None:
    """δ (mm) of the selected ``position_shift`` model-form terms, their inverse-variance mean over the
    channels that have one (None: no shift selected)."""
    shifts = [(c.params["delta"], c.stderr.get("delta", float("nan"))) for c in selection.candidates
              if c.selected and c.plausible and _kind(c.name) == "position_shift"]
    if not shifts:
        return None
    weights = [1.0 / e ** 2 if np.isfinite(e) and e > 0 else 1.0 for _, e in shifts]
    return float(np.average([d for d, _ in shifts], weights=weights))


#: A frame shift is refused when another channel's δ differs from it by more than this fraction of it
#: (plus 3 of that δ's standard errors). Measured (docs/diagnosis.md): true frame shifts of 0.3-0.6 mm
#: read the same δ on yoke travel and roll to within 13 % of it; the multibody baseline's roll shifts
#: (+0.05 to +0.29 mm) meet a yoke δ of 0.00-0.03 mm, the yoke shifts (0.65, 0.90 mm) a roll δ of 0.01-0.02 mm.
FRAME_AGREEMENT = 0.5


@dataclass(frozen=True)
class Contradiction:
    """The channel whose own position shift excludes the frame shift the others selected: its δ (mm)
    and that δ's standard error (mm)."""

    channel: str
    delta_mm: float
    stderr_mm: float


def shift_contradiction(selection: Selection, shift_mm: float) -> Contradiction | None:
    """The first channel whose ``position_shift`` estimate (selected or from its last trial fit) excludes
    a frame shift of ``shift_mm``: |δ − shift| > :data:`FRAME_AGREEMENT`·|shift| + 3σ_δ (None: every
    channel agrees, or none can tell: an estimate without a finite σ says nothing)."""
    for c in selection.candidates:
        if _kind(c.name) != "position_shift":
            continue
        delta, stderr = c.params["delta"], c.stderr.get("delta", float("nan"))
        if np.isfinite(stderr) and abs(delta - shift_mm) > FRAME_AGREEMENT * abs(shift_mm) + 3.0 * stderr:
            return Contradiction(c.channels[0], float(delta), float(stderr))
    return None


def channel_shift_words(name: str, delta_mm: float, explained: float, contradiction: Contradiction) -> str:
    """A position shift on one channel that another channel refuses, in words."""
    other = channel(contradiction.channel).label
    return (f"the {channel(name).label} prediction fits best read {delta_mm:+.3g} mm along the stroke, but the "
            f"{other} shows {contradiction.delta_mm:+.3g} ± {contradiction.stderr_mm:.2g} mm: not the bench's and "
            f"the CMM's frames (they would move both), the model's own {channel(name).label} form is off, "
            f"not a physical effect ({100 * explained:.0f} % of the structure)")


def in_cmm_frame(run_data: RunData, predicted: Mapping[str, np.ndarray],
                 shift_mm: float) -> tuple[RunData, dict[str, np.ndarray]]:
    """The run with its rack positions moved by ``shift_mm`` into the CMM report's frame, and the baseline
    of the model-form channels (yoke travel, roll) read there: what the model would have predicted with
    the frames aligned. The other channels' predictions are left as they are."""
    kin = run_data.kinematics
    s, direction = np.asarray(kin.rack_position_mm, float), np.asarray(kin.direction)
    moved = replace(kin, rack_position_mm=s + shift_mm)
    baseline = dict(predicted) | {ch: shifted_along_stroke(np.asarray(predicted[ch], float), s, direction, shift_mm)
                                  for ch in MODEL_FORM_CHANNELS if ch in predicted}
    return replace(run_data, kinematics=moved), baseline


def excess_structure(name: str, floor: Floor, remaining: np.ndarray) -> Structure:
    """The per-space scatter beyond the CMM's, in words (domain ``space_scatter``)."""
    e, ch = floor.excess, channel(name)
    unit = ch.symbol
    text = (f"{ch.label}: the per-space residual is {e.ratio:.1f}× what the CMM's uncertainty explains "
            f"(σ {e.sigma_run:.3g} {unit} a space against {e.sigma_cmm:.3g} {unit})")
    if e.spaces:
        text += "; spaces " + ", ".join(f"{k:02d}" for k in e.spaces[:6]) + " stand out"
    links = [(abs(r), f"the predicted {ch.label} (r = {r:.2f})") for r in (e.with_baseline,) if np.isfinite(r)]
    links += [(abs(r), f"the rack position (r = {r:.2f})") for r in (e.with_position,) if np.isfinite(r)]
    strong = [words for size, words in sorted(links, reverse=True) if size >= 0.5]
    text += f"; it correlates with {strong[0]}" if strong else "; it follows neither the prediction nor the position"
    weight = float(np.mean(np.sum(floor.noise.basis ** 2, axis=1)))
    share = (e.sigma_run ** 2 - e.sigma_cmm ** 2) * weight / max(rms(remaining) ** 2, 1e-300)
    return Structure(name, "space_scatter", text, float(np.clip(share, 0.0, 1.0)),
                     {"ratio": e.ratio, "sigma_space_run": e.sigma_run, "sigma_space_cmm": e.sigma_cmm,
                      "statistic": e.statistic, "spaces": list(e.spaces),
                      "correlation_with_baseline": e.with_baseline, "correlation_with_position": e.with_position})


def _candidate_dict(c: Candidate) -> dict:
    short = [SHORT_NAMES[x] for x in c.channels]
    return _clean({
        "effect": c.name, "channel": "+".join(short), "explained_fraction": c.explained_fraction,
        "criterion": c.criterion, "params": c.params, "plausible": c.plausible,
        "channels": short, "explained_by_channel": {SHORT_NAMES[k]: v for k, v in c.explained_by_channel.items()},
        "stderr": c.stderr, "problems": list(c.problems), "selected": c.selected, "step": c.step, "k": c.k,
        "units": c.units, "amplitude_params": list(c.amplitudes),
    })


def _clean(value):
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    if isinstance(value, Mapping):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    return value
