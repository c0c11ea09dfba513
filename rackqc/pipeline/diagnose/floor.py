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

That σ_s is then tested against what the CMM's stated uncertainty explains
(:mod:`rackqc.pipeline.diagnose.cmm`): the REML likelihood ratio of the run's σ_s against the CMM's,
above its 0.1 % point (χ²₁ 10.83) with the run's the larger, is per-space structure — a model
error, a rack defect — not scatter. The floor then keeps the CMM's σ_s and the excess is reported
(:class:`SpaceExcess`), never folded into the floor. Where the run agrees with the CMM, the floor
takes the CMM's σ_s too (~23 spaces estimate σ_s to ±16 % only); only a run significantly *below*
it (a CMM better than stated) keeps its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.pipeline.diagnose.blocks import block_gains, passes_bic
from rackqc.pipeline.diagnose.fit import ModelFit
from rackqc.pipeline.diagnose.noise import NoiseModel, criterion_at, estimate_noise, structure_blocks
from rackqc.pipeline.diagnose.problem import Problem
from rackqc.pipeline.diagnose.selection import DELTA_BIC_THRESHOLD

#: χ²₁ at 0.1 %: a run's per-space scatter this far beyond the CMM's is structure.
EXCESS_CHI2 = 10.83
#: A space stands out when its mean residual is beyond this many of the CMM's σ_s.
STAND_OUT = 3.0


@dataclass(frozen=True)
class SpaceExcess:
    """Per-space scatter beyond what the CMM explains.

    sigma_run, sigma_cmm: σ_s of the run and from the CMM's uncertainty (channel unit); statistic:
    the REML likelihood ratio; spaces: numbers (1-based) of the spaces whose mean residual stands out;
    correlation: of the spaces' mean residual with the baseline's value at them, and with rack position.
    """

    sigma_run: float
    sigma_cmm: float
    statistic: float
    spaces: tuple[int, ...]
    with_baseline: float
    with_position: float

    @property
    def ratio(self) -> float:
        return self.sigma_run / self.sigma_cmm


@dataclass(frozen=True, eq=False)
class Floor:
    """A channel's noise model after the diagnosis, the generic blocks that still hold structure,
    and the run's per-space scatter beyond the CMM's (None when there is none to speak of)."""

    noise: NoiseModel
    structured_blocks: tuple[str, ...]
    excess: SpaceExcess | None = None
    sigma_space_run: float = float("nan")
    sigma_space_cmm: float = float("nan")


def refine_floor(problem: Problem, fit: ModelFit, remaining: Mapping[str, np.ndarray], kin: Kinematics,
                 product: Product, threshold: float = DELTA_BIC_THRESHOLD,
                 expected: Mapping[str, float] | None = None, baseline: Mapping[str, np.ndarray] | None = None,
                 space_position_mm: np.ndarray | None = None) -> dict[str, Floor]:
    """Per channel: σ_s re-estimated given the fitted effects, tested against ``expected`` (module docstring).

    remaining: per channel, the residual after the fitted effects (at the channel's rows).
    expected: per channel, the σ_s the CMM's uncertainty explains (:func:`~rackqc.pipeline.diagnose.cmm.
    expected_space_sigma`); baseline: the prediction per channel (all samples), for the correlation.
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
        noise = estimate_noise(remaining[name], noise.basis, X, sigma_white=noise.sigma_white, bound_by=ch.y)
        cmm = (expected or {}).get(name, float("nan"))
        excess = space_excess(remaining[name], noise, X, cmm, kin.rack_position_mm[rows],
                              None if baseline is None or name not in baseline else np.asarray(baseline[name])[rows],
                              space_position_mm)
        # The CMM's stated σ_s is the better figure wherever the run does not contradict it from below.
        used = NoiseModel(noise.sigma_white, cmm, noise.basis) if excess or consistent(remaining[name], noise, X, cmm) \
            else noise
        out[name] = Floor(used, tuple(kept), excess, noise.sigma_space, cmm)
    return out


def consistent(residual: np.ndarray, noise: NoiseModel, X: np.ndarray, sigma_cmm: float) -> bool:
    """Whether the run's σ_s is not significantly below the CMM's (likelihood ratio below χ²₁ 0.1 %)."""
    sw, B = noise.sigma_white, noise.basis
    if not (sigma_cmm > 0 and sw > 0 and B.shape[1]):
        return False
    if noise.sigma_space >= sigma_cmm:
        return True
    y = residual / sw
    return criterion_at(y, B, X, (sigma_cmm / sw) ** 2) - criterion_at(y, B, X, (noise.sigma_space / sw) ** 2) \
        <= EXCESS_CHI2


def space_excess(residual: np.ndarray, noise: NoiseModel, X: np.ndarray, sigma_cmm: float,
                 rack_position_mm: np.ndarray, baseline: np.ndarray | None,
                 space_position_mm: np.ndarray | None) -> SpaceExcess | None:
    """The run's σ_s against the CMM's: a :class:`SpaceExcess` when significantly larger, else None."""
    sw, B = noise.sigma_white, noise.basis
    if not (sigma_cmm > 0 and noise.sigma_space > sigma_cmm and sw > 0 and B.shape[1]):
        return None
    y = residual / sw
    statistic = criterion_at(y, B, X, (sigma_cmm / sw) ** 2) - criterion_at(y, B, X, (noise.sigma_space / sw) ** 2)
    if not statistic > EXCESS_CHI2:
        return None
    means = np.linalg.lstsq(B, residual - residual.mean(), rcond=None)[0]
    node = np.argmax(B, axis=0)                        # the sample where each space weighs most
    at = rack_position_mm[node]
    numbers = (np.argmin(np.abs(np.asarray(space_position_mm)[None, :] - at[:, None]), axis=1) + 1
               if space_position_mm is not None else np.arange(1, B.shape[1] + 1))
    centred = means - np.median(means)
    spaces = tuple(int(numbers[j]) for j in np.argsort(-np.abs(centred)) if abs(centred[j]) > STAND_OUT * sigma_cmm)
    return SpaceExcess(noise.sigma_space, sigma_cmm, float(statistic), spaces,
                       _correlation(means, baseline[node]) if baseline is not None else float("nan"),
                       _correlation(means, at))


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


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
