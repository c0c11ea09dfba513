"""True parameters of the effects the sample plant hides in its bench signals.

Each gear set draws its own parameters, at sizes a plant meets, and large
enough that the diagnosis can not only find them but size each amplitude
within 15 %: every range starts at ≥ 24 standard errors of the fit from the
CMM report (the largest σ seen, at the *worst* mesh phase), so that 15 % of the
smallest is ≥ 3.6 σ. What limits them is not the bench noise (yoke ~0.4 µm,
roll ~0.0007°) but the CMM report's own scatter, which reaches the bench
through the model as one error per tooth space (yoke ~1 µm, roll ~0.002°);
``python tests/diagnose/floor_report.py`` measures the σ, and
docs/diagnosis.md ("How small an effect it can find") gives them:

================  ===========================  ====================  ==============================
effect            drawn                        largest σ of the fit  a plant's scale
================  ===========================  ====================  ==============================
pinion_runout     e 5–20 µm, ψ uniform         e 0.21 µm             radial runout 2e = 10–40 µm
pinion_pitch      largest |f_p| 15–20 µm       0.55 µm per tooth     ISO 1328-1 f_pT ±16.5 µm (gr. 8)
pinion_helix      largest |Δβ| 0.03–0.05°      0.0011° per tooth     11–19 µm over the 22 mm face;
                                                                     f_HβT ±16.5 µm (gr. 8)
yoke_friction     ±2–4 µm yoke, ±0.002–0.004°  0.006 µm, 1.0e-5°     the yoke guide's hysteresis
                  roll (random signs)
thermal_drift     ±0.05–0.2 µm/s, per run      0.00034 µm/s          a transducer warming up
rack_bow          bow ±30–45 µm, S ±0–3 µm     1.0 µm, 0.37 µm       a straightened hardened bar:
                                                                     ≤ 50–100 µm over its length
================  ===========================  ====================  ==============================

(ISO 1328-1:2013 tolerances of grade 8, eq. 5 and 10, for this pinion: m_n 2 mm, d 15.6 mm,
b 22 mm.) The per-tooth σ are those at a mesh phase near 0, where the pattern
interpolates between the same nodes as the CMM error; at phase 0.5 they are
five to seven times smaller.

Parameters are drawn in the *assembly frame*: pinion angle 0 where the rack
stands at −stroke, the same for every run of the gear set; each run's file
frame follows by :meth:`PinionLockedEffect.shift_pinion_zero` (per-tooth values
relabelled by whole teeth: :func:`rackqc.sample_data.plant._frame_shift`). Per-tooth
patterns have zero mean because that mean is a channel offset, which no bench
can tell from the file's own zero.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from rackqc.domain.product import Product
from rackqc.effects.base import Effect, Parameter
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.physics.analytical import per_space_values
from rackqc.physics.interpolate import along_stroke

#: Effects that belong to the run (the bench), not to the gear set: drawn per run.
PER_RUN = frozenset({"thermal_drift"})


def _sign(rng: np.random.Generator) -> float:
    return float(rng.choice([-1.0, 1.0]))


def _zero_mean_pattern(rng: np.random.Generator, teeth: int, peak: float) -> np.ndarray:
    """Per-tooth values with zero mean whose largest magnitude is ``peak``."""
    v = rng.normal(size=teeth)
    v -= v.mean()
    return peak * v / np.abs(v).max()


def _runout(rng, product, effect):
    return {"e": rng.uniform(5.0, 20.0), "psi": rng.uniform(-180.0, 180.0)}


def _pitch(rng, product, effect):
    values = _zero_mean_pattern(rng, product.pinion.teeth, rng.uniform(15.0, 20.0))
    return {effect.param_name(k): v for k, v in enumerate(values)}


def _helix(rng, product, effect):
    values = _zero_mean_pattern(rng, product.pinion.teeth, rng.uniform(0.03, 0.05))
    return {effect.param_name(k): v for k, v in enumerate(values)}


def _friction(rng, product, effect):
    return {"a_yoke": _sign(rng) * rng.uniform(2.0, 4.0), "a_roll": _sign(rng) * rng.uniform(0.002, 0.004)}


def _drift(rng, product, effect):
    return {"rate": _sign(rng) * rng.uniform(0.05, 0.2)}


def _bow(rng, product, effect):
    return {"bow": _sign(rng) * rng.uniform(30.0, 45.0), "s_bow": rng.uniform(-3.0, 3.0)}


_DRAWS: dict[str, Callable[[np.random.Generator, Product, Effect], dict]] = {
    "pinion_runout": _runout, "pinion_pitch": _pitch, "pinion_helix": _helix,
    "yoke_friction": _friction, "thermal_drift": _drift, "rack_bow": _bow,
}


def hidden_effects(names, product: Product) -> dict[str, Effect]:
    """Instances of the named built-in effects, fitted to ``product``; unknown names are an error."""
    unknown = [n for n in names if n not in BUILTIN_EFFECTS]
    if unknown:
        raise ValueError(f"unknown hidden effect(s) {unknown}; built-in effects are {sorted(BUILTIN_EFFECTS)}")
    return {name: for_product(BUILTIN_EFFECTS[name], product) for name in dict.fromkeys(names)}


def draw_params(name: str, effect: Effect, product: Product, rng: np.random.Generator) -> dict[str, float]:
    """True parameters of ``effect`` for one gear set (or run), in the assembly frame."""
    return {k: float(v) for k, v in _DRAWS[name](rng, product, effect).items()}


# --- effects no catalogue has ---------------------------------------------------------------
#
# The harder proof (issue 13, docs/diagnosis.md "Proof against a model that is wrong"): effects
# the diagnosis is never given as candidates, of different kinds. They live here, not in
# rackqc.effects, so that no registry lists them; a test that wants one as a plug-in writes it.

def _half_stroke_mm(kin) -> float:
    return max(float(np.nanmax(np.abs(kin.rack_position_mm))), 1e-9)


class RollGainAlongStroke(Effect):
    """The roll follows the prediction with a gain that changes along the stroke (a rack whose
    torsional stiffness the model does not have): Δroll = (g0 + g1·s/s_half)·roll_predicted."""

    name = "roll_gain_along_stroke"
    physics = "the roll follows the predicted roll with a gain varying along the stroke"
    channels = ("rack_roll",)
    parameters = (Parameter("g0", "1", 0.0, -1.0, 1.0, amplitude=True, doc="gain at mid stroke"),
                  Parameter("g1", "1", 0.0, -1.0, 1.0, amplitude=True, doc="gain change per half stroke"))

    def contribution(self, ctx, params):
        s = np.asarray(ctx.kinematics.rack_position_mm, float) / _half_stroke_mm(ctx.kinematics)
        roll = np.asarray(ctx.baseline["rack_roll"], float)
        return {"rack_roll": (params["g0"] + params["g1"] * s) * roll}


class YokeGainInTime(Effect):
    """The yoke transducer's gain drifts during the run: Δyoke = g·(t/T)·(yoke_predicted − its mean).

    Of the travel's variation: a gain on the model's mean as well would be a linear drift in time,
    which is thermal_drift's to claim, and rightly."""

    name = "yoke_gain_in_time"
    physics = "the yoke reading's gain rises in time over the run"
    channels = ("yoke_position",)
    parameters = (Parameter("g", "1", 0.0, -1.0, 1.0, amplitude=True, doc="gain change over the run"),)

    def contribution(self, ctx, params):
        t = np.asarray(ctx.kinematics.time_s, float)
        span = max(float(t[-1] - t[0]), 1e-9)
        yoke = np.asarray(ctx.baseline["yoke_position"], float)
        return {"yoke_position": params["g"] * (t - t[0]) / span * (yoke - np.nanmean(yoke))}


class WithinToothRipple(Effect):
    """A ripple of three waves per pinion tooth on the yoke (profile waviness of the pinion)."""

    name = "within_tooth_ripple"
    physics = "the pinion flank's waviness: three waves per tooth on the yoke travel"
    channels = ("yoke_position",)
    WAVES_PER_TOOTH = 3
    parameters = (Parameter("amplitude", "um", 0.0, 0.0, 20.0, amplitude=True, doc="ripple amplitude"),
                  Parameter("phase", "deg", 0.0, -180.0, 180.0, doc="phase at pinion angle 0"))

    def contribution(self, ctx, params):
        theta = np.radians(np.asarray(ctx.kinematics.pinion_angle_deg, float))
        order = self.WAVES_PER_TOOTH * ctx.product.pinion.teeth
        return {"yoke_position": params["amplitude"] * np.sin(order * theta + np.radians(params["phase"]))}


class SpaceDent(Effect):
    """A local defect at one tooth space (a dent the CMM's probe missed): a bump of the yoke where
    that space meshes, the same in both strokes, a third of a rack pitch wide (1σ)."""

    name = "space_dent"
    physics = "a dent at one tooth space the CMM did not see: a local bump of the yoke travel"
    channels = ("yoke_position",)
    parameters = (Parameter("depth", "um", 0.0, -50.0, 50.0, amplitude=True, doc="bump height"),
                  Parameter("space", "1", 0.0, 0.0, 100.0, doc="index of the tooth space"))

    def contribution(self, ctx, params):
        s = np.asarray(ctx.kinematics.rack_position_mm, float)
        centre = float(np.asarray(ctx.rack.position_mm, float)[int(round(params["space"]))])
        width = ctx.product.transverse_pitch_mm / 3.0
        return {"yoke_position": params["depth"] * np.exp(-0.5 * ((s - centre) / width) ** 2)}


OUTSIDE_EFFECTS: dict[str, type[Effect]] = {e.name: e for e in (RollGainAlongStroke, YokeGainInTime,
                                                                 WithinToothRipple, SpaceDent)}
#: The channel each outside effect acts on, for grading a diagnosis against the truth.
OUTSIDE_CHANNEL = {name: e.channels[0] for name, e in OUTSIDE_EFFECTS.items()}


def _space_with_neighbours(product: Product, rng: np.random.Generator) -> float:
    """A space well inside the stroke (its neighbours meshed in both strokes of the rack drive)."""
    return float(rng.integers(5, product.rack.tooth_spaces - 5))


_OUTSIDE_DRAWS: dict[str, Callable[[np.random.Generator, Product, Effect], dict]] = {
    "roll_gain_along_stroke": lambda rng, p, e: {"g0": 0.0, "g1": _sign(rng) * rng.uniform(0.3, 0.5)},
    "yoke_gain_in_time": lambda rng, p, e: {"g": _sign(rng) * rng.uniform(0.3, 0.5)},
    "within_tooth_ripple": lambda rng, p, e: {"amplitude": rng.uniform(1.5, 3.0), "phase": rng.uniform(-180, 180)},
    "space_dent": lambda rng, p, e: {"depth": _sign(rng) * rng.uniform(6.0, 10.0),
                                     "space": _space_with_neighbours(p, rng)},
}
_DRAWS.update(_OUTSIDE_DRAWS)


def outside_effects(names, product: Product) -> dict[str, Effect]:
    """Instances of the named outside-the-catalogue effects."""
    return {name: OUTSIDE_EFFECTS[name]() for name in dict.fromkeys(names) if name in OUTSIDE_EFFECTS}


# --- baseline model errors -------------------------------------------------------------------
#
# The bench follows a model slightly different from the one the diagnosis uses: the generator
# writes the bench signals from this one, the diagnosis predicts with the seed's analytical model.
# Each changes yoke travel and roll (the rack drive's channels the catalogue acts on); force and
# torque stay the analytical model's.

#: name -> (what it is, the drawn size's unit).
MODEL_ERRORS = {
    "engagement_shape": ("the bench blends neighbouring tooth spaces smoothly (3t² − 2t³) instead of the seed's "
                         "linear interpolation (§5.1)", "1"),
    "gain": ("yoke travel and roll follow the prediction with a constant gain 1 + g", "1"),
    "position_shift": ("the bench's rack position is shifted against the CMM's space positions by δ", "mm"),
}
_ERROR_DRAWS = {
    "engagement_shape": lambda rng: 1.0,
    "gain": lambda rng: _sign(rng) * rng.uniform(0.05, 0.10),
    "position_shift": lambda rng: _sign(rng) * rng.uniform(0.3, 0.6),
}


def draw_model_errors(names, rng: np.random.Generator) -> dict[str, float]:
    """The size of each named model error for one gear set (unknown names are an error)."""
    unknown = [n for n in names if n not in MODEL_ERRORS]
    if unknown:
        raise ValueError(f"unknown model error(s) {unknown}; known are {sorted(MODEL_ERRORS)}")
    return {n: float(_ERROR_DRAWS[n](rng)) for n in dict.fromkeys(names)}


def _smooth_along_stroke(pos: np.ndarray, values: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Per-space values blended with the smoothstep weight 3t² − 2t³ (NaN outside the spaces)."""
    j = np.clip(np.searchsorted(pos, s, side="right") - 1, 0, len(pos) - 2)
    t = (s - pos[j]) / (pos[j + 1] - pos[j])
    w = t * t * (3.0 - 2.0 * t)
    out = values[..., j] * (1.0 - w) + values[..., j + 1] * w
    return np.where((s >= pos[0]) & (s <= pos[-1]), out, np.nan)


def erroneous_prediction(product: Product, rack, rack_position_mm: np.ndarray, errors: dict[str, float],
                         exact: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The bench's model: ``exact`` (the analytical prediction, same samples) with yoke travel (µm)
    and roll (deg) replaced by the model with ``errors`` (:data:`MODEL_ERRORS`) applied."""
    if not errors:
        return exact
    per_space = per_space_values(product, rack)
    pos = np.asarray(per_space.position_mm, float)
    values = np.stack([per_space.cdv_total_um, per_space.roll_exact_deg])
    s = np.asarray(rack_position_mm, float) + errors.get("position_shift", 0.0)
    yoke, roll = (_smooth_along_stroke(pos, values, s) if "engagement_shape" in errors
                  else along_stroke(pos, values, s))
    gain = 1.0 + errors.get("gain", 0.0)
    return dict(exact) | {"yoke_position": gain * yoke, "rack_roll": gain * roll}


def ar1_noise(phi: float, sigma: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """Stationary AR(1) noise of standard deviation ``sigma``: x_k = φ x_{k−1} + e_k (slow drift, φ → 1)."""
    e = rng.normal(0.0, sigma * np.sqrt(1.0 - phi * phi), n)
    x = np.empty(n)
    x[0] = rng.normal(0.0, sigma)
    for k in range(1, n):
        x[k] = phi * x[k - 1] + e[k]
    return x
