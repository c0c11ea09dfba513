"""Summary statistics of one bench run, kept in SQL beside the Parquet samples."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rackqc.domain.channels import PREDICTED

#: Channels summarised; rack force is summarised as a magnitude, since its sign
#: only says which way the drive pushed (formats.md).
SUMMARISED = PREDICTED


def run_stats(data: Mapping) -> dict:
    """Per channel, overall and per stroke: min, max, mean and peak-to-peak.

    ``data`` maps channel -> samples: ``BenchRun.columns`` (numpy arrays) or a data frame.
    """
    out: dict = {}
    strokes = _stroke_slices(np.asarray(data["stroke"]))
    for channel in SUMMARISED:
        if channel not in data:
            continue
        values = _signal(data, channel)
        out[channel] = {"all": _describe(values)}
        for stroke, rows in strokes:
            out[channel][f"stroke_{stroke}"] = _describe(values[rows])
    return out


def _stroke_slices(stroke: np.ndarray) -> list[tuple[int, slice]]:
    """Strokes are contiguous in time (the readers number them in order), so slices suffice."""
    starts = np.r_[0, np.flatnonzero(np.diff(stroke)) + 1]
    ends = np.r_[starts[1:], len(stroke)]
    return [(int(stroke[a]), slice(a, b)) for a, b in zip(starts, ends)]


def typed_columns(stats: dict) -> dict:
    """The summary columns of ``rackqc.db.models.BenchRun`` from :func:`run_stats`."""
    def pick(channel: str, what: str) -> float | None:
        return stats.get(channel, {}).get("all", {}).get(what)

    return {
        "yoke_pp_um": pick("yoke_position", "pp"),
        "roll_pp_deg": pick("rack_roll", "pp"),
        "rack_force_min_N": pick("rack_force", "min"),
        "rack_force_max_N": pick("rack_force", "max"),
        "pinion_torque_min_Nm": pick("pinion_torque", "min"),
        "pinion_torque_max_Nm": pick("pinion_torque", "max"),
    }


def _signal(data: Mapping, channel: str) -> np.ndarray:
    values = np.asarray(data[channel], dtype=float)
    return np.abs(values) if channel == "rack_force" else values


def _describe(values: np.ndarray) -> dict:
    lo, hi = float(values.min()), float(values.max())
    return {"min": lo, "max": hi, "mean": float(values.mean()), "pp": hi - lo}
