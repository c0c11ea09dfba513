"""Bench kinematics: where the rack and pinion are at each sample of a run, which pinion tooth
and which rack tooth space are in mesh, and per-tooth patterns spread over the pinion angle.

The pinion angle zero is arbitrary in every bench file (docs/formats.md): tooth 1 is the
tooth in mesh at θ = 0 of that file, tooth k at θ = (k − 1)·360°/z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rackqc.domain.product import Product


@dataclass(frozen=True)
class Kinematics:
    """Per-sample motion of one bench run.

    time_s (s), rack_position_mm (mm, the space at y = s is on the pinion),
    direction (+1 rack moving toward +y, -1 back), pinion_angle_deg (deg,
    unwrapped; its zero is arbitrary per file).
    """

    time_s: np.ndarray
    rack_position_mm: np.ndarray
    direction: np.ndarray
    pinion_angle_deg: np.ndarray

    @classmethod
    def from_columns(cls, columns) -> Kinematics:
        """The run's own measured motion from its stored columns (a data frame or a mapping of
        arrays: ``time`` s, ``rack_position`` mm, ``direction``, ``pinion_angle`` deg if recorded,
        else NaN), so that predicted and measured samples pair one to one."""
        n = len(columns["time"])
        angle = np.asarray(columns["pinion_angle"], float) if "pinion_angle" in columns else np.full(n, np.nan)
        return cls(np.asarray(columns["time"], float), np.asarray(columns["rack_position"], float),
                   np.asarray(columns["direction"], int), angle)

    @classmethod
    def rack_drive(cls, product: Product, stroke_mm: float = 75.0, speed_mm_s: float = 5.0,
                   rate_hz: float = 100.0, pinion_zero_deg: float = 0.0) -> "Kinematics":
        """Nominal rack-drive cycle: -stroke to +stroke and back at constant speed."""
        n_half = int(round(2 * stroke_mm / speed_mm_s * rate_hz))
        up = np.linspace(-stroke_mm, stroke_mm, n_half)
        s = np.concatenate([up, up[::-1]])
        direction = np.concatenate([np.ones(n_half, int), -np.ones(n_half, int)])
        t = np.arange(2 * n_half) / rate_hz
        theta = pinion_zero_deg + (s + stroke_mm) * 360.0 / product.travel_per_rev_mm
        return cls(t, s, direction, theta)

    @classmethod
    def pinion_drive(cls, product: Product, stroke_mm: float = 75.0, speed_deg_s: float = 30.0,
                     rate_hz: float = 100.0) -> "Kinematics":
        """Nominal pinion-drive run: the pinion turned at constant speed over one stroke."""
        total_deg = 2 * stroke_mm * 360.0 / product.travel_per_rev_mm
        theta = np.arange(0.0, total_deg, speed_deg_s / rate_hz)
        s = -stroke_mm + theta * product.travel_per_rev_mm / 360.0
        t = np.arange(len(theta)) / rate_hz
        return cls(t, s, np.ones(len(theta), int), theta)


def tooth_pattern(theta_deg: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-tooth values spread over the pinion angle, periodic in one revolution.

    Parameters
    ----------
    theta_deg : array of float
        Pinion angle (deg, any number of turns, the file's zero).
    values : array of float, length z
        One value per pinion tooth; tooth k (0-based) is in mesh at θ = k·360/z.

    Returns
    -------
    array like ``theta_deg``: linear interpolation between the two teeth that
    share the mesh, so the signal is continuous and repeats every 360°.
    """
    values = np.asarray(values, dtype=float)
    z = len(values)
    u = np.asarray(theta_deg, dtype=float) * (z / 360.0)
    k = np.floor(u)
    frac = u - k
    k = k.astype(np.int64) % z
    return values[k] * (1.0 - frac) + values[(k + 1) % z] * frac


def shift_tooth_values(values: np.ndarray, offset_deg: float) -> np.ndarray:
    """The per-tooth values of the same pattern seen with the pinion zero moved.

    In the new frame θ' = θ + ``offset_deg``; its tooth k is in mesh at
    θ' = k·360/z, i.e. at θ = k·360/z − offset of the old frame. A whole number
    of tooth pitches is an exact re-indexing; a fraction resamples the
    piecewise-linear pattern at the new nodes (exact at the nodes).
    """
    values = np.asarray(values, dtype=float)
    z = len(values)
    nodes = np.arange(z) * (360.0 / z) - offset_deg
    return tooth_pattern(nodes, values)


def wrap_deg(angle: float) -> float:
    """Angle in (−180, 180] deg."""
    wrapped = (angle + 180.0) % 360.0 - 180.0
    return 180.0 if wrapped == -180.0 else wrapped


def mesh_phase(pinion_angle_deg: np.ndarray, rack_position_mm: np.ndarray, space_position_mm: np.ndarray,
               teeth: int) -> float:
    """Distance, in rack pitches (0 to 0.5), between the rack positions where a pinion tooth is
    centred in mesh (θ ≡ 0 mod 360°/z in the file's frame) and the tooth-space centres.

    Near 0 a per-tooth pinion pattern interpolates between the same nodes as the
    per-space CMM error and only its period tells the two apart (docs/diagnosis.md).
    """
    return abs(mesh_shift(pinion_angle_deg, rack_position_mm, space_position_mm, teeth))


def mesh_shift(pinion_angle_deg: np.ndarray, rack_position_mm: np.ndarray, space_position_mm: np.ndarray,
               teeth: int) -> float:
    """:func:`mesh_phase` with its sign (−0.5 to 0.5): how far, in rack pitches, the teeth's
    in-mesh positions lie past the tooth-space centres; it grows by z/360 per degree of
    encoder offset."""
    theta = np.asarray(pinion_angle_deg, dtype=float)
    s = np.asarray(rack_position_mm, dtype=float)
    pos = np.asarray(space_position_mm, dtype=float)
    ok = np.isfinite(theta) & np.isfinite(s)
    if not ok.any() or len(pos) < 2 or not np.all(np.isfinite(pos)):
        return float("nan")
    pitch = float(np.median(np.diff(pos)))
    tooth = theta[ok] * teeth / 360.0                 # fractional tooth index in mesh
    space = (s[ok] - pos[0]) / pitch                  # fractional space index on the pinion
    return float(np.angle(np.mean(np.exp(2j * np.pi * (tooth - space)))) / (2 * np.pi))
