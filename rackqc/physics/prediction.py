"""What a model predicts for a bench run: the channel values per sample.

Every model (the analytical one of seed §5, a multibody one later) returns a
:class:`Prediction`, so comparisons and diagnosis never depend on which model
made it. Arrays are per sample, shape (n_samples,) for one gear set or
(n_sets, n_samples) for a population.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rackqc.domain.channels import CHANNELS, PREDICTED


@dataclass(frozen=True, eq=False)
class PerSpace:
    """Per-tooth-space values behind a prediction, shape (..., n_spaces).

    position_mm (mm); roll_exact_deg (seed eq. 12-14), roll_approx_deg
    (eq. 15), yaw_deg (eq. 15), deg; the centre-distance terms of eq. 16,
    cdv_pitch_um, cdv_lead_um, cdv_overball_um and their sum cdv_total_um, µm.
    """

    position_mm: np.ndarray
    roll_exact_deg: np.ndarray
    roll_approx_deg: np.ndarray
    yaw_deg: np.ndarray
    cdv_pitch_um: np.ndarray
    cdv_lead_um: np.ndarray
    cdv_overball_um: np.ndarray
    cdv_total_um: np.ndarray


@dataclass(frozen=True, eq=False)
class Prediction:
    """Predicted bench channels per sample, NaN where the model has no value.

    yoke_position_um: yoke travel, µm (grows with the centre distance; zero
        is the model's own, the bench's zero is arbitrary).
    rack_roll_deg: rack roll, deg, right-handed about +y (zero likewise).
    rack_force_N: drive force on the rack, N, positive toward +y.
    pinion_torque_Nm: pinion torque, N·m.
    per_space: the per-space values the prediction was built from, or None
        for a model that has none.
    """

    yoke_position_um: np.ndarray
    rack_roll_deg: np.ndarray
    rack_force_N: np.ndarray
    pinion_torque_Nm: np.ndarray
    per_space: PerSpace | None = None

    def channels(self) -> dict[str, np.ndarray]:
        """Canonical channel name -> predicted array, in the store's units."""
        return {name: getattr(self, CHANNELS[name].prediction) for name in PREDICTED}
