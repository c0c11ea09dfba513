"""One run's prediction as stored: checked, laid out like the measurement, summarised.

Pure functions of arrays and frames; the worker feeds them from the store.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pandas as pd

from rackqc.domain.channels import CHANNELS, PREDICTED
from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.prediction import Prediction
from rackqc.pipeline.ingest.bench_stats import run_stats, typed_columns

#: Channel -> its model-error column of rackqc.db.models.Prediction (the channel table's rms_column).
RMS_COLUMNS = {name: CHANNELS[name].rms_column for name in PREDICTED}
#: Columns of a prediction file besides the predicted channels: the run's own motion and strokes.
MOTION_COLUMNS = ("time", "rack_position")


class PredictionFailed(ValueError):
    """The inputs do not allow a prediction; the message says which input lacks what."""


def predicted_channels(samples: pd.DataFrame) -> list[str]:
    """The channels a run is predicted in: those its test records (rack drive: yoke, roll, force;
    pinion drive: torque), so that every predicted sample has its measured one."""
    return [c for c in PREDICTED if c in samples]


def missing_spaces_in_stroke(rack: RackGeometry, product: Product, rack_position_mm: np.ndarray) -> list[int]:
    """Space numbers lacking a value the interpolation over the run's stroke would read (seed §5.1)."""
    missing = rack.missing_spaces()
    if not missing:
        return []
    # A missing POS leaves a hole in the positions: the drawing's position stands in for it.
    y = np.where(np.isfinite(rack.position_mm), rack.position_mm, RackGeometry.perfect(product).position_mm)
    lo, hi = np.nanmin(rack_position_mm), np.nanmax(rack_position_mm)
    first = max(int(np.searchsorted(y, lo, side="right")) - 1, 0)
    last = min(int(np.searchsorted(y, hi, side="left")), rack.n_spaces - 1)
    return [j for j in missing if first + 1 <= j <= last + 1]


def describe_missing(rack: RackGeometry, spaces: list[int]) -> str:
    """'07 (position_mm, helix_l_deg), 12 (pitch_um)': which quantities each space lacks."""
    parts = []
    for j in spaces:
        lacking = [f.name for f in fields(RackGeometry) if np.isnan(getattr(rack, f.name)[j - 1])]
        parts.append(f"{j:02d} ({', '.join(lacking)})")
    return ", ".join(parts)


def prediction_frame(samples: pd.DataFrame, prediction: Prediction, channels: list[str]) -> pd.DataFrame:
    """The prediction in the measurement's layout (series store columns), or PredictionFailed on NaN."""
    predicted = {c: np.asarray(v, dtype=float) for c, v in prediction.channels().items() if c in channels}
    bad = np.zeros(len(samples), dtype=bool)
    for values in predicted.values():
        bad |= ~np.isfinite(values)
    if bad.any():
        s = samples["rack_position"].to_numpy(float)[bad]
        raise PredictionFailed(f"the model gives no value at {int(bad.sum())} of {len(bad)} samples "
                               f"(rack position {np.nanmin(s):.2f}..{np.nanmax(s):.2f} mm)")
    frame = samples[list(MOTION_COLUMNS)].copy()
    for channel, values in predicted.items():
        frame[channel] = values
    frame["stroke"], frame["direction"] = samples["stroke"], samples["direction"]
    return frame


def summary_columns(samples: pd.DataFrame, frame: pd.DataFrame) -> dict:
    """Predicted summaries (as bench_runs has them) and the model error per channel, NULL where not predicted."""
    columns = typed_columns(run_stats(frame))
    for channel, column in RMS_COLUMNS.items():
        columns[column] = _rms_after_offset(samples[channel], frame[channel]) if channel in frame else None
    return columns


def empty_summary() -> dict:
    """Every summary column, NULL: what an error row has."""
    return typed_columns({}) | dict.fromkeys(RMS_COLUMNS.values())


def _rms_after_offset(measured: pd.Series, predicted: pd.Series) -> float:
    # The bench's zero is arbitrary (formats.md): one constant per run and channel, fitted by
    # least squares, is removed; what remains is the rms about the mean, i.e. the standard deviation.
    return float(np.nanstd(measured.to_numpy(float) - predicted.to_numpy(float)))
