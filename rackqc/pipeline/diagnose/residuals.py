"""Measured minus predicted, per channel, after one constant offset per file and channel.

The zero of yoke position, rack roll and pinion angle is arbitrary in every
bench file (docs/formats.md), so a comparison may remove one constant per file
and channel, fitted by least squares, and never one per stroke: a per-stroke
offset would swallow exactly the direction-dependent effects diagnosis looks for.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from rackqc.physics.prediction import Prediction
from rackqc.pipeline.diagnose.rundata import RunData


def raw_residuals(run: RunData, baseline: Prediction | Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Measured − predicted for every channel that is both measured and predicted.

    NaN where either side has no value (e.g. outside the measured tooth spaces).
    """
    predicted = baseline.channels() if isinstance(baseline, Prediction) else dict(baseline)
    out = {}
    for name, measured in run.measured.items():
        if name in predicted:
            values = np.asarray(measured, dtype=float) - np.asarray(predicted[name], dtype=float)
            if np.isfinite(values).sum() > 3:
                out[name] = values
    return out


def remove_offset(values: np.ndarray) -> tuple[np.ndarray, float]:
    """The residual minus its least-squares constant (the mean of the finite samples), and that constant."""
    offset = float(np.nanmean(values))
    return values - offset, offset


def residuals(run: RunData, baseline: Prediction | Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per channel, measured − predicted after one least-squares offset per file and channel."""
    return {name: remove_offset(values)[0] for name, values in raw_residuals(run, baseline).items()}


def rms(values: np.ndarray) -> float:
    """Root mean square of the finite samples."""
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.nanmean(values * values)))
