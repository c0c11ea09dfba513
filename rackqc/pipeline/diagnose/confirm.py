"""Does a selected effect still hold when the CMM scatter is profiled under both hypotheses?

The selection judges every candidate under the noise model the diagnosis
started from, whose σ_s was estimated with the generic blocks that held
structure kept out (``problem.first_noise``). When a block fires by chance —
the χ² point of that test is only approximate with ~20 tooth spaces, and it
fires on about 3 % of clean racks at its nominal 1 % — σ_s comes out low, and
a chance once-per-revolution part of the rack's CMM error can then pass as a
small runout. Here each selected effect is tested as the generic blocks are
(``blocks.py``): a likelihood ratio with σ_s at its own best under "without
it" and "with it", the other selected effects held at their fit, and the same
ΔBIC rule.
"""

from __future__ import annotations

import math

import numpy as np

from rackqc.pipeline.diagnose.fit import ModelFit
from rackqc.pipeline.diagnose.noise import deviance
from rackqc.pipeline.diagnose.problem import Problem


def profiled_criterion(problem: Problem, name: str, fit: ModelFit) -> float:
    """ΔBIC of the selected term ``name`` against the model's other terms, σ_s profiled per channel."""
    term = problem.terms[name].linearized(fit.values[name])        # a nonlinear term by its tangent space
    others = [problem.terms[n] for n in fit.terms if n != name]
    gain = 0.0
    for c in problem.touched(term):
        ch = problem.channels[c]
        y = ch.y - sum((t.contribution(fit.values[t.name])[c][ch.rows] for t in others if c in t.channels),
                       np.zeros(ch.n))
        held = np.ones((ch.n, 1))
        with_term = np.column_stack([held, term.columns[c][ch.rows]])
        noise = ch.noise
        gain += deviance(y, noise.basis, held, noise.sigma_white) - \
            deviance(y, noise.basis, with_term, noise.sigma_white)
    k = problem.rank(name)
    return float(-gain + k * math.log(max(problem.samples(problem.channels_of(name)), 2)))
