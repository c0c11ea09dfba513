"""The analytical model of seed §5 as one chain: CMM rack -> bench channels.

Per tooth space: roll (eq. 12-14, exact form), yaw and the small-angle roll
(eq. 15), centre-distance variation (eq. 16). Along the stroke: linear
interpolation between spaces (§5.1), yoke load, rack force and pinion torque
(docs/physics.md). Like pvlib's ModelChain, the object holds only the product
and every step is a pure function of arrays, so one call serves one gear set
or a whole population.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Sequence

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.centre_distance import centre_distance_terms
from rackqc.physics.friction import pinion_torque_Nm, rack_force_N, yoke_force_N
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.interpolate import along_stroke
from rackqc.physics.prediction import PerSpace, Prediction
from rackqc.physics.roll import roll_approx, roll_exact, yaw_deg

#: Gear sets per block of the population call: keeps each block's arrays
#: (sets x samples) in cache and the peak memory at a few blocks.
CHUNK_SETS = 64


class AnalyticalModel:
    """Seed §5 for one product. ``predict`` for one gear set, ``predict_population`` for many."""

    #: Bumped when a change of the code changes the predictions (compute recomputes them).
    REVISION = 1

    def __init__(self, product: Product):
        self.product = product

    def predict(self, rack: RackGeometry, kin: Kinematics) -> Prediction:
        """Bench channels of one gear set (seed §5), arrays (n_samples,) in the units of
        :class:`Prediction`: yoke µm, roll deg, force N, torque N·m."""
        per_space = per_space_values(self.product, rack)
        channels = _along_stroke(self.product, per_space, kin.rack_position_mm, kin.direction)
        return Prediction(*channels, per_space=per_space)

    def predict_population(self, racks: Sequence[RackGeometry] | RackGeometry,
                           kin: Kinematics | Sequence[Kinematics]) -> Prediction:
        """See :func:`predict_population`."""
        return predict_population(self.product, racks, kin)


def predict_population(product: Product, racks: Sequence[RackGeometry] | RackGeometry,
                       kin: Kinematics | Sequence[Kinematics],
                       chunk_sets: int = CHUNK_SETS) -> Prediction:
    """Bench channels of many gear sets in one vectorised pass, arrays (n_sets, n_samples).

    racks: a list of RackGeometry (same number of spaces), or one RackGeometry
    whose fields are already stacked (n_sets, n_spaces). kin: one Kinematics
    for every set (arrays (n_samples,), e.g. the nominal cycle), one with
    arrays (n_sets, n_samples), or a list of equal-length Kinematics, one per set.
    """
    rack = stack_racks(racks)
    s, direction = _stack_kinematics(kin)
    per_space = per_space_values(product, rack)
    n_sets, n_samples = rack.position_mm.shape[0], s.shape[-1]
    if s.ndim == 2 and s.shape[0] != n_sets:
        raise ValueError(f"{s.shape[0]} runs for {n_sets} gear sets")
    out = [np.empty((n_sets, n_samples)) for _ in range(4)]
    for start in range(0, n_sets, chunk_sets):
        block = slice(start, start + chunk_sets)
        sub = PerSpace(*(getattr(per_space, f.name)[block] for f in fields(PerSpace)))
        channels = _along_stroke(product, sub, _rows(s, block), _rows(direction, block))
        for target, values in zip(out, channels):
            target[block] = values
    return Prediction(*out, per_space=per_space)


def per_space_values(product: Product, rack: RackGeometry) -> PerSpace:
    """Seed eq. 12-16 for every tooth space of a rack (fields of any shape (..., n_spaces))."""
    angles = (rack.helix_l_deg, rack.helix_r_deg, rack.press_l_deg, rack.press_r_deg)
    cdv = centre_distance_terms(rack.pitch_um, rack.helix_l_deg, rack.helix_r_deg,
                                rack.overball_dev_mm, product.rack.helix_angle_deg,
                                product.rack.face_width_mm, product.rack.normal_pressure_angle_deg)
    arrays = (rack.position_mm, roll_exact(*angles), roll_approx(*angles),
              yaw_deg(rack.helix_l_deg, rack.helix_r_deg),
              cdv.pitch_um, cdv.lead_um, cdv.overball_um, cdv.total_um)
    return PerSpace(*np.broadcast_arrays(*arrays))


def stack_racks(racks: Sequence[RackGeometry] | RackGeometry) -> RackGeometry:
    """One RackGeometry with fields (n_sets, n_spaces) from a list of racks (or as given)."""
    if isinstance(racks, RackGeometry):
        return racks if np.ndim(racks.position_mm) == 2 else _stack([racks])
    return _stack(list(racks))


def _stack(racks: list[RackGeometry]) -> RackGeometry:
    sizes = {r.n_spaces for r in racks}
    if len(sizes) != 1:
        raise ValueError(f"racks must all have the same number of tooth spaces, got {sorted(sizes)}")
    return RackGeometry(*(np.stack([getattr(r, f.name) for r in racks]) for f in fields(RackGeometry)))


def _stack_kinematics(kin: Kinematics | Sequence[Kinematics]) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(kin, Kinematics):
        return np.asarray(kin.rack_position_mm, float), np.asarray(kin.direction)
    lengths = {len(k.rack_position_mm) for k in kin}
    if len(lengths) != 1:
        raise ValueError(f"one Kinematics per set must all have the same length, got {sorted(lengths)}")
    return (np.stack([k.rack_position_mm for k in kin]).astype(float),
            np.stack([k.direction for k in kin]))


def _rows(a: np.ndarray, block: slice) -> np.ndarray:
    """The block's rows of a per-set array; a stroke shared by all sets as it is."""
    return a[block] if a.ndim == 2 else a


def _along_stroke(product: Product, per_space: PerSpace, s: np.ndarray, direction: np.ndarray):
    """Yoke travel (µm), roll (deg), rack force (N), pinion torque (N·m) at rack positions s (mm)."""
    # One search of the spaces serves both interpolated quantities.
    yoke_um, roll_deg = along_stroke(per_space.position_mm,
                                     np.stack([per_space.cdv_total_um, per_space.roll_exact_deg]), s)
    f_yoke = yoke_force_N(yoke_um, product.yoke.preload_N, product.yoke.spring_rate_N_per_mm)
    fr = product.friction
    force = rack_force_N(direction, f_yoke, fr.bush_force_N, fr.yoke_mu, fr.mesh_mu,
                         product.rack.normal_pressure_angle_deg)
    return yoke_um, roll_deg, force, pinion_torque_Nm(force, product.travel_per_rev_mm)
