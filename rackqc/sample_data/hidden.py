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
from rackqc.effects.base import Effect
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product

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
