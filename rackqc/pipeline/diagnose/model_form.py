"""Model-form terms: generic ways the baseline itself may be wrong, built from the baseline alone.

A catalogue effect is physics the model leaves out; these are the ways the model's own shape may
be off, and they compete with the effects by the same criterion (ΔBIC in :mod:`selection`). When
one of them is selected, its share of the residual is reported under ``unexplained`` with
``domain: "model_form"`` and no physical effect is concluded for it. With b the baseline of one
channel, b̄ its mean over the run, s the rack position (s_half the half stroke), t the time over
the run (T its length), b' = db/ds along each stroke and u the position's fraction (0-1) of its
tooth-space interval of length Δ:

============================  ==========================================  ======================
term                          contribution                                 says
============================  ==========================================  ======================
``gain``                      ((1 − λ)·g − λ) · b                          a gain on the prediction
``gain_along_stroke``         g · (s/s_half) · (b − b̄)                     a gain varying along the stroke
``gain_in_time``              g · (2t/T − 1) · (b − b̄)                     a gain varying in time
``position_shift``            b(s + δ) − b(s), along each stroke           the CMM's and the bench's
                                                                           position frames differ by δ mm
``engagement_shape``          (a·u(1−u)(2u−1) + c·u(1−u)) · b' · Δ         neighbouring spaces share the
                                                                           load in another shape than
                                                                           the seed's linear blend (§5.1)
============================  ==========================================  ======================

(b − b̄: the file's zero is a nuisance offset, and a gain times a constant would be a drift or a
shape of its own.) The smoothstep blend 3u² − 2u³ of neighbouring values differs from the linear
one by u(1−u)(2u−1)·Δv, Δv = b'·Δ: ``engagement_shape`` with a = 1.

The constant gain is corrected for regression dilution (errors in variables). b is the prediction
from the CMM's values, so it carries the CMM's per-space error e (σ_s per space, what the CMM's
stated uncertainty explains, :mod:`cmm`), and the residual measured − b carries −e: a least-squares
coefficient c of b reads E[c] = (1 − λ)·g − λ, λ = σ_s² / var(v) with v the prediction's per-space
values (:func:`gain_dilution`), which pulls a positive gain towards zero and pushes a negative one
away (−0.054 on the yoke of clean gear sets, docs/diagnosis.md). The term is that affine function of
g, so the fit returns g itself and the amplitude test asks whether g, not c, differs from zero. The
gains varying along the stroke or in time need no correction: their weights average to zero.

When another model's prediction of the same run is given (the multibody one beside the analytical
baseline), ``model_difference`` g · (b_other − b) competes as well (:class:`ModelDifference`): g ≈ 1
says the bench follows the other model. The diagnosis never runs a model for it: the caller passes
the prediction it has (a multibody run costs ~1 s, three times the diagnosis' budget).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from rackqc.domain.channels import channel as channel_of
from rackqc.domain.product import Product
from rackqc.effects.base import Effect, EffectContext, Parameter
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.diagnose.cmm import expected_space_sigma, prediction_space_values

#: Channels model-form terms are built for: those the CMM report reaches through the model.
CHANNELS = ("yoke_position", "rack_roll")
PREFIX = "model_form:"

_PARAMETERS = {
    "gain": (Parameter("g", "1", 0.0, -1.0, 1.0, amplitude=True, doc="gain − 1 on the prediction"),),
    "gain_along_stroke": (Parameter("g", "1", 0.0, -2.0, 2.0, amplitude=True, doc="gain change per half stroke"),),
    "gain_in_time": (Parameter("g", "1", 0.0, -2.0, 2.0, amplitude=True, doc="gain change per half run"),),
    "position_shift": (Parameter("delta", "mm", 0.0, -5.0, 5.0, amplitude=True, doc="bench − CMM position"),),
    "engagement_shape": (Parameter("a", "1", 0.0, -5.0, 5.0, amplitude=True, doc="antisymmetric blend change"),
                         Parameter("c", "1", 0.0, -5.0, 5.0, amplitude=True, doc="symmetric blend change")),
}
KINDS = tuple(_PARAMETERS)


class ModelForm(Effect):
    """One model-form term on one channel (module docstring); ``dilution``: λ of the constant gain
    (:func:`gain_dilution`; 0: uncorrected)."""

    def __init__(self, kind: str, channel: str, dilution: float = 0.0):
        self.kind, self.channel, self.dilution = kind, channel, float(dilution)
        self.name = term_name(kind, channel_of(channel).short)
        self.physics = f"model form: {kind.replace('_', ' ')} of the {channel_of(channel).label} prediction"
        self.channels = (channel,)
        self.parameters = _PARAMETERS[kind]
        self._sorted: tuple | None = None      # (ctx, its StrokeInterpolation): see _strokes

    def _strokes(self, ctx: EffectContext, b: np.ndarray) -> "StrokeInterpolation":
        """The baseline's strokes sorted by position, once per run: a fit evaluates the shift ~10 times
        for each of ~40 fits a diagnosis, and the sort was most of each evaluation."""
        if self._sorted is None or self._sorted[0] is not ctx:
            kin = ctx.kinematics
            self._sorted = (ctx, StrokeInterpolation(b, np.asarray(kin.rack_position_mm, float),
                                                     np.asarray(kin.direction)))
        return self._sorted[1]

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        b = np.asarray(ctx.baseline[self.channel], float)
        if self.kind == "position_shift":
            return {self.channel: self._strokes(ctx, b).shifted(params["delta"]) - b}
        coefficients = np.array([params[p.name] for p in self.parameters])
        if self.kind == "gain":
            coefficients = (1.0 - self.dilution) * coefficients - self.dilution
        return {self.channel: _regressors(self.kind, ctx, b) @ coefficients}


#: λ at most: beyond it the CMM's error is as large as the prediction's own spread, and a gain
#: cannot be told from it (the correction 1/(1 − λ) would only amplify noise).
MAX_DILUTION = 0.5


def gain_dilution(space_values: Mapping[str, np.ndarray], space_sigma: Mapping[str, float]) -> dict[str, float]:
    """Per channel, λ = σ_s² / var(v): the share of the spread of the prediction's per-space values v
    (channel units, one a tooth space: ``per_space_values`` of the CMM report) that is the CMM's own
    error of σ_s per space (``space_sigma``: what the CMM's stated uncertainty explains,
    :func:`~rackqc.pipeline.diagnose.cmm.expected_space_sigma`). Clipped to [0, MAX_DILUTION]; 0 where
    either is unknown."""
    out = {}
    for channel, values in space_values.items():
        v = np.asarray(values, float)
        v = v[np.isfinite(v)]
        sigma = float(space_sigma.get(channel, float("nan")))
        spread = float(np.var(v, ddof=1)) if len(v) > 2 else float("nan")
        ok = np.isfinite(sigma) and np.isfinite(spread) and spread > 0
        out[channel] = float(np.clip(sigma * sigma / spread, 0.0, MAX_DILUTION)) if ok else 0.0
    return out


def rack_gain_dilution(product: Product, rack: RackGeometry,
                       space_sigma: Mapping[str, float] | None = None) -> dict[str, float]:
    """:func:`gain_dilution` of this rack's prediction: its per-space values, and the σ_s per space
    ``space_sigma`` (default: what the CMM's default uncertainty explains). Of the rack and the CMM
    alone, so the same in the CMM's and the bench's position frames."""
    if space_sigma is None:
        space_sigma = expected_space_sigma(product, rack)
    return gain_dilution(prediction_space_values(product, rack), space_sigma)


def _regressors(kind: str, ctx: EffectContext, b: np.ndarray) -> np.ndarray:
    """The term's columns (n_samples, n_parameters) for the baseline ``b``."""
    kin = ctx.kinematics
    s = np.asarray(kin.rack_position_mm, float)
    centred = b - np.nanmean(b)
    if kind == "gain":
        return b[:, None]       # the coefficient (1 − λ)·g − λ: see ModelForm.contribution
    if kind == "gain_along_stroke":
        return (s / max(np.nanmax(np.abs(s)), 1e-9) * centred)[:, None]
    if kind == "gain_in_time":
        t = np.asarray(kin.time_s, float)
        span = max(float(t[-1] - t[0]), 1e-9)
        return ((2 * (t - t[0]) / span - 1.0) * centred)[:, None]
    slope = slope_along_stroke(b, s, np.asarray(kin.direction))
    pos = np.asarray(ctx.rack.position_mm, float)
    j = np.clip(np.searchsorted(pos, s, side="right") - 1, 0, len(pos) - 2)
    width = pos[j + 1] - pos[j]
    u = np.clip((s - pos[j]) / width, 0.0, 1.0)
    dv = slope * width
    return np.column_stack([u * (1 - u) * (2 * u - 1) * dv, u * (1 - u) * dv])


def shifted_along_stroke(values: np.ndarray, s: np.ndarray, direction: np.ndarray, delta_mm: float) -> np.ndarray:
    """``values`` read at rack position s + δ within each stroke: the prediction of a bench whose position
    frame is δ mm off the CMM's. Interpolated between the run's own samples (the model's prediction is
    piecewise linear between tooth spaces, seed §5.1, and sampled far finer than a space), extended by
    the end slope beyond a stroke's ends; values that are not finite stay as they are.

    Exact, not the first-order δ·b': b' jumps at every space, so δ·b' leaves a kink of
    δ·Δb' at each of them, which a per-tooth pinion pattern half follows (a 0.3-0.6 mm shift then made
    ``pinion_pitch``/``pinion_helix`` in 3 of 10 clean gear sets, docs/diagnosis.md)."""
    return StrokeInterpolation(values, s, direction).shifted(delta_mm)


class StrokeInterpolation:
    """:func:`shifted_along_stroke` for one run's values, the strokes split and sorted once (what does
    not depend on δ), so that each δ costs one ``np.interp`` a stroke: the ``position_shift`` fit
    evaluates it for every step of its optimiser."""

    def __init__(self, values: np.ndarray, s: np.ndarray, direction: np.ndarray):
        self.values = np.array(values, float)
        self.strokes = []            # (its samples, the finite ones sorted, x, y, low and high end slopes)
        edges = np.flatnonzero(np.diff(direction) != 0) + 1
        for part in np.split(np.arange(len(values)), edges):
            ok = part[np.isfinite(self.values[part])]
            if len(ok) < 2 or np.ptp(s[ok]) <= 0:
                continue
            order = ok[np.argsort(s[ok])]
            x, y = s[order], self.values[order]
            low_slope = (y[1] - y[0]) / max(x[1] - x[0], 1e-12)
            high_slope = (y[-1] - y[-2]) / max(x[-1] - x[-2], 1e-12)
            self.strokes.append((part, s[part], np.isfinite(self.values[part]), x, y, low_slope, high_slope))

    def shifted(self, delta_mm: float) -> np.ndarray:
        out = self.values.copy()
        for part, s_part, finite, x, y, low_slope, high_slope in self.strokes:
            target = s_part + delta_mm
            inside = np.interp(target, x, y)
            inside = np.where(target < x[0], y[0] + (target - x[0]) * low_slope, inside)
            inside = np.where(target > x[-1], y[-1] + (target - x[-1]) * high_slope, inside)
            out[part] = np.where(finite, inside, out[part])
        return out


def slope_along_stroke(values: np.ndarray, s: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """d(values)/ds within each stroke (central differences; one-sided at a stroke's ends), 0 where NaN."""
    out = np.zeros(len(values))
    edges = np.flatnonzero(np.diff(direction) != 0) + 1
    for part in np.split(np.arange(len(values)), edges):
        if len(part) >= 2 and np.ptp(s[part]) > 0:
            with np.errstate(invalid="ignore", divide="ignore"):
                out[part] = np.gradient(values[part], s[part])
    return np.where(np.isfinite(out), out, 0.0)


class ModelDifference(ModelForm):
    """The difference between another model's prediction and the baseline's, as a term: g · (b_other − b).

    g = 1: the bench follows the other model (the multibody one's load sharing and contact spikes,
    issue 15); 0 < g < 1: partly. Built only when both predictions of the run are at hand."""

    PARAMETERS = (Parameter("g", "1", 0.0, -3.0, 3.0, amplitude=True,
                            doc="share of the other model's difference from the baseline"),)

    def __init__(self, channel: str, difference: np.ndarray, other_model: str):
        self.kind, self.channel, self.other_model = "model_difference", channel, other_model
        self.difference = np.where(np.isfinite(difference), difference, 0.0)
        label = channel_of(channel).label
        self.name = f"{PREFIX}model_difference:{channel_of(channel).short}"
        self.physics = f"model form: the {other_model} prediction's difference from the baseline's {label}"
        self.channels = (channel,)
        self.parameters = self.PARAMETERS

    def contribution(self, ctx: EffectContext, params: Mapping[str, float]) -> dict[str, np.ndarray]:
        return {self.channel: params["g"] * self.difference}


def model_form_terms(channels, other: Mapping[str, np.ndarray] | None = None,
                     other_model: str = "multibody", dilution: Mapping[str, float] | None = None) -> list[ModelForm]:
    """Every model-form term for the channels of ``channels`` it is built for; with ``other`` (another
    model's prediction of the same samples), also the difference of the two as a term per channel;
    ``dilution``: per channel λ of the constant gain (:func:`gain_dilution`; none: uncorrected)."""
    terms = [ModelForm(kind, ch, (dilution or {}).get(ch, 0.0) if kind == "gain" else 0.0)
             for ch in CHANNELS if ch in channels for kind in KINDS]
    if other is not None:
        terms += [ModelDifference(ch, np.asarray(other[ch], float) - np.asarray(channels[ch], float), other_model)
                  for ch in CHANNELS if ch in channels and ch in other]
    return terms


def profiled_gains(problem, selection, threshold: float):
    """The selection with each channel's constant gain it left out looked at again, the CMM scatter σ_s
    profiled under "without it" and "with it" (:func:`~rackqc.pipeline.diagnose.confirm.profiled_criterion`,
    the test the selection confirms its terms by): the gain joins when it passes there and is plausible.

    Why only the gain: its regressor b is the per-space values interpolated, so a gain's signal g·v is
    itself per-space scatter, and the selection's noise model, whose σ_s is estimated from the residual
    before any term, takes it for CMM scatter: a +30 % roll gain raised σ_s threefold (0.0059° against
    0.0019° clean) and so the gain's standard error, and it missed the ΔBIC threshold (−9.7, −8.5)."""
    from rackqc.pipeline.diagnose.confirm import profiled_criterion
    from rackqc.pipeline.diagnose.fit import fit_model
    from rackqc.pipeline.diagnose.selection import with_term

    for channel in CHANNELS:
        name = term_name("gain", channel_of(channel).short)
        if name not in problem.terms or name in selection.selected:
            continue
        starts = {n: selection.final.fits[n].params for n in selection.selected if not problem.terms[n].linear}
        fit = fit_model(problem, [*selection.selected, name], starts=starts)
        criterion = profiled_criterion(problem, name, fit)
        if criterion <= threshold:
            selection = with_term(problem, selection, name, fit, criterion) or selection
    return selection


def term_name(kind: str, short: str) -> str:
    """A model-form term's candidate name, e.g. ``model_form:gain:roll`` (kind, channel short name)."""
    return f"{PREFIX}{kind}:{short}"


def is_model_form(name: str) -> bool:
    return name.startswith(PREFIX)


def describe(term: ModelForm, params: Mapping[str, float], explained: float) -> str:
    """The finding in words, e.g. 'the roll follows the prediction with a gain rising 0.5 per stroke half-length'."""
    label = channel_of(term.channel).label
    k = term.kind
    if k == "gain":
        what = f"the {label} follows the prediction with a gain of {1 + params['g']:.3g}"
    elif k == "gain_along_stroke":
        what = (f"the {label} follows the prediction with a gain {'rising' if params['g'] > 0 else 'falling'} "
                f"{abs(params['g']):.2g} per stroke half-length")
    elif k == "gain_in_time":
        what = (f"the {label} follows the prediction with a gain {'rising' if params['g'] > 0 else 'falling'} "
                f"{abs(params['g']):.2g} per half run in time")
    elif k == "model_difference":
        what = (f"the {label} follows the {term.other_model} prediction's difference from the baseline by "
                f"{params['g']:.2g} of it")
    elif k == "position_shift":
        what = f"the bench's rack position is {params['delta']:+.3g} mm off the CMM report's space positions"
    else:
        what = (f"neighbouring tooth spaces share the {label} in another shape than the model's linear blend "
                f"(antisymmetric {params['a']:.2g}, symmetric {params['c']:.2g}; smoothstep is 1, 0)")
    return f"{what}: the baseline's own form is off, not a physical effect ({100 * explained:.0f} % of the structure)"
