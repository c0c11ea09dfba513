"""The noise floor once the diagnosis is made: σ_s again, given the effects found.

Before the diagnosis σ_s is estimated with the generic low-order blocks that
hold structure removed (:func:`rackqc.pipeline.diagnose.problem.first_noise`): safe,
but where a block is removed it spends degrees of freedom that the effect it
stands for may not need. Afterwards the effects that were found are known; σ_s
is estimated again by REML with the offset, the found effects' columns
(tangents for nonlinear ones) and only those generic blocks that still hold
significant structure (ΔBIC ≤ −10 on the likelihood ratio, σ_s profiled) as
fixed effects. A block that still holds structure is thereby kept out of the floor,
and reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.pipeline.diagnose.blocks import block_gains, passes_bic
from rackqc.pipeline.diagnose.fit import ModelFit
from rackqc.pipeline.diagnose.noise import NoiseModel, estimate_noise, structure_blocks
from rackqc.pipeline.diagnose.problem import Problem
from rackqc.pipeline.diagnose.selection import DELTA_BIC_THRESHOLD


@dataclass(frozen=True, eq=False)
class Floor:
    """A channel's noise model after the diagnosis, and the generic blocks that still hold structure."""

    noise: NoiseModel
    structured_blocks: tuple[str, ...]


def refine_floor(problem: Problem, fit: ModelFit, remaining: Mapping[str, np.ndarray], kin: Kinematics,
                 product: Product, threshold: float = DELTA_BIC_THRESHOLD) -> dict[str, Floor]:
    """Per channel: σ_s re-estimated given the fitted effects (module docstring).

    remaining: per channel, the residual after the fitted effects (at the channel's rows).
    """
    out = {}
    for name, ch in problem.channels.items():
        fitted = _fitted_columns(problem, fit, name)
        rows = ch.rows
        blocks = structure_blocks(kin.rack_position_mm[rows], kin.pinion_angle_deg[rows], product.pinion.teeth)
        held = np.column_stack([np.ones(ch.n)] + ([fitted] if fitted.size else []))
        noise = ch.noise
        gains = block_gains(remaining[name], noise.basis, noise.sigma_white, held, blocks)
        kept = [b for b, g in gains.items() if passes_bic(*g, ch.n, threshold)]
        X = np.column_stack([held] + [blocks[b] for b in kept])
        noise = estimate_noise(remaining[name], noise.basis, X, sigma_white=noise.sigma_white)
        out[name] = Floor(noise, tuple(kept))
    return out


def _fitted_columns(problem: Problem, fit: ModelFit, channel: str) -> np.ndarray:
    """Columns of the fitted terms on one channel (tangents at the fit for nonlinear terms)."""
    ch = problem.channels[channel]
    columns = []
    for name in fit.terms:
        term = problem.terms[name]
        if channel in problem.touched(term):
            cols = term.linearized(fit.values[name]).columns[channel][ch.rows]
            columns.append(cols[:, np.any(cols != 0, axis=0)])
    return np.column_stack(columns) if columns else np.zeros((ch.n, 0))
