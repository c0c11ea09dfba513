"""Centre-distance variation of one tooth space from its CMM values (seed §5.2, eq. 16).

Read as docs/physics.md fixes it:

    ΔCD_j = |Δp_j| / (2 tan α_n) + k · |tan Δβ_j| / (2 tan α_n) + ΔM_j

Every term is returned in µm, as the yoke channel is recorded; the functions
broadcast over any array shape (tooth spaces, gear sets, ...).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rackqc.physics.roll import yaw_deg

_UM_PER_MM = 1000.0


@dataclass(frozen=True, eq=False)
class CentreDistanceTerms:
    """The three terms of seed eq. 16 per tooth space, µm each."""

    pitch_um: np.ndarray
    lead_um: np.ndarray
    overball_um: np.ndarray

    @property
    def total_um(self) -> np.ndarray:
        """ΔCD of seed eq. 16, µm: the sum of the pitch, lead and over-ball terms."""
        return self.pitch_um + self.lead_um + self.overball_um


def centre_distance_terms(pitch_um, helix_l_deg, helix_r_deg, overball_dev_mm,
                          helix_nominal_deg, face_width_mm, pressure_angle_deg) -> CentreDistanceTerms:
    """Pitch, lead and over-ball terms of the centre-distance variation, µm (seed eq. 16).

    pitch_um: single pitch deviation Δp into the space, µm.
    helix_l_deg, helix_r_deg: measured helix angle of the L / R flank, deg.
    overball_dev_mm: over-ball deviation ΔM (actual − nominal), mm.
    helix_nominal_deg, face_width_mm (k), pressure_angle_deg (nominal α_n):
    drawing values, deg / mm / deg.

    The pitch term is |Δp| / (2 tan α_n) (seed §5.2.2). The lead term is
    k · |tan Δβ| / (2 tan α_n) (seed §5.2.3) with Δβ the mean helix deviation of
    the space's two flanks: a space skewed either way against the pinion is
    tighter, hence the magnitude, as for the pitch term. The over-ball term is
    ΔM itself (seed §5.2.1: a shift of the pitch line), signed.
    """
    two_tan_alpha = 2.0 * np.tan(np.radians(pressure_angle_deg))
    # The mean helix of the two flanks is the yaw of eq. 15: the direction
    # the pinion actually meshes along, compared with the drawing's helix.
    lead_dev_rad = np.radians(yaw_deg(helix_l_deg, helix_r_deg) - helix_nominal_deg)
    return CentreDistanceTerms(
        pitch_um=np.abs(np.asarray(pitch_um, dtype=float)) / two_tan_alpha,
        lead_um=face_width_mm * np.abs(np.tan(lead_dev_rad)) / two_tan_alpha * _UM_PER_MM,
        overball_um=np.asarray(overball_dev_mm, dtype=float) * _UM_PER_MM,
    )
