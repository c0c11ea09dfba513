"""Quasi-static equilibrium of rack, pinion and yoke at many rack positions at once
(docs/physics.md, "Lightweight multibody model"; seed §4, Table 1).

Bodies and degrees of freedom per position: the rack's yoke travel w (mm,
its radial move away from the pinion against the preloaded yoke spring), its
roll φ (rad, about its own axis, which no joint restrains: bush and yoke are
cylindrical), the pinion angle θ (rad, free in the rack-drive test) and the
rack position s (mm, free in the pinion-drive test); the test fixes one of θ
and s. The yoke liner (seed Table 2, K = 1.44e6 N/mm) is taken rigid: in
series with the spring it only shifts the yoke's zero, by preload / K =
0.6 µm, since the spring load changes by less than 0.1 % along a stroke.

Equilibrium is the stationary point of the potential U = Σ ∫ f dδ +
preload·w + rate·w²/2, so the balances are the gradient of U:

    ∂U/∂w = -Σ f n_z' + F_yoke = 0     radial force on the rack (mesh vs yoke spring)
    ∂U/∂φ = -M_roll = 0                 moment about the rack axis
    ∂U/∂θ = -T_pinion = 0               moment about the pinion axis (rack drive)
    ∂U/∂s = -F_y = 0                    axial force on the rack (pinion drive)

with the stiffness matrix Σ f' ∇δ ∇δᵀ + rate (w, w) as Jacobian (the terms
f ∇²δ of the rotations are 1e-5 to 2e-4 of it, measured against finite
differences, and left out).

The flanks are kept as one flat set over all positions: only those within
reach of their planes somewhere on the face, about half of a (position ×
space × side) block, so each Newton iteration touches only those; each
flank's line load is integrated along the face by flank_line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from rackqc.physics.multibody.contact import REACH_ROLL, contact_force, penetration_gradient, rolled_normal
from rackqc.physics.multibody.flank_line import FlankPose, face_pieces, gauss_nodes, loaded_intervals
from rackqc.physics.multibody.pinion_surface import PinionFlanks, contact_roll
from rackqc.physics.multibody.rack_flanks import SIDES, FlankPlanes

#: Columns of a pose (and of the gradient): yoke travel, roll, pinion angle, rack position.
W, ROLL, THETA, S = 0, 1, 2, 3
#: Free coordinates per test: θ turns freely in the rack drive, s slides freely in the pinion drive.
FREE = {"rack_drive": (W, ROLL, THETA), "pinion_drive": (W, ROLL, S)}
#: Extra roll-parameter margin (rad) when flanks are picked at the start pose:
#: Newton moves θ by µrad and φ by mrad, far less than this.
PICK_MARGIN = 0.05


@dataclass(frozen=True, eq=False)
class ContactSet:
    """The pinion flanks within reach of their rack planes at some positions, flat arrays (n_fl,).

    row: the position each flank belongs to; normal_x/y/z, offset: its rack plane (rack
    frame); chi_offset: its tooth section angle at x = 0 minus θ (rad); side σ;
    stiffness: K_flank / b, the flank's stiffness per mm of face width (N/mm^a per mm);
    flank: index tooth * 2 + (0 L, 1 R) of the pinion flank.
    """

    row: np.ndarray
    normal_x: np.ndarray
    normal_y: np.ndarray
    normal_z: np.ndarray
    offset: np.ndarray
    chi_offset: np.ndarray
    side: np.ndarray
    stiffness: np.ndarray
    flank: np.ndarray

    def of_rows(self, keep: np.ndarray) -> "ContactSet":
        """The flanks of the positions where ``keep`` (n_pos,) is True, rows renumbered 0.."""
        pick = keep[self.row]
        renumber = np.cumsum(keep) - 1
        arrays = {f.name: getattr(self, f.name)[pick] for f in fields(self)}
        arrays["row"] = renumber[arrays["row"]]
        return ContactSet(**arrays)


def spaces_in_reach(flanks: PinionFlanks) -> int:
    """Spaces either side of the rack position that a pinion tooth can touch.

    A tooth section is within reach while its contact roll parameter is in
    (form_edge_end_roll, roll_max + REACH_ROLL) (flank_line.face_pieces); with
    u* = ω_b + α_t ∓ χ and χ = χ_0 + x tan β / r_p over the face width, that
    bounds the tooth angle |χ_0|, i.e. |s - y_j| / r_p.
    """
    low = flanks.form_edge_end_roll
    centre = flanks.base_angle_rad + math.atan(flanks.transverse_tan_alpha)
    half_face = 0.5 * abs(flanks.lead_rad_per_mm) * flanks.face_width_mm
    chi_max = max(centre - low, flanks.roll_max + REACH_ROLL - centre) + half_face + PICK_MARGIN
    return int(math.ceil(chi_max / flanks.tooth_pitch_rad))


def contact_set(planes: FlankPlanes, flanks: PinionFlanks, start: np.ndarray, reference: int,
                stiffness_N_per_mm: float) -> ContactSet:
    """The flanks within reach at the start poses (n_pos, 4) of the positions.

    Space ``reference`` holds pinion tooth 0 at θ = 0; space j holds tooth
    (j - reference) mod z, whose section at x is turned by θ - (j - reference)
    2π/z + x tan β / r_p. Spaces the rack lacks, or without a CMM value, take
    no load. stiffness_N_per_mm: K_flank, of a flank pressed evenly along its face.
    """
    n = planes.position_mm.size
    above = np.searchsorted(planes.position_mm, start[:, S], side="right")   # y_{above-1} <= s < y_above
    reach = spaces_in_reach(flanks)
    space = above[:, None] + np.arange(-reach, reach)                         # (n_pos, n_win)
    present = (space >= 0) & (space < n)
    j = np.clip(space, 0, n - 1)
    order = space - reference
    shape = space.shape + (2,)
    normal = planes.normal[j]                                                  # (n_pos, n_win, 2, 3)
    chi = np.broadcast_to(-order[..., None] * flanks.tooth_pitch_rad, shape)
    side = np.broadcast_to(SIDES, shape)
    _, nz = rolled_normal(normal[..., 0], normal[..., 2], start[:, ROLL, None, None])
    roll = contact_roll(normal[..., 1], nz, start[:, THETA, None, None] + chi, side, flanks.base_angle_rad)
    # The roll parameter sweeps lead · b across the face: pick the flanks whose sweep meets the reach.
    sweep = 0.5 * abs(flanks.lead_rad_per_mm) * flanks.face_width_mm + PICK_MARGIN
    low = flanks.form_edge_end_roll
    pick = ((roll + sweep > low) & (roll - sweep < flanks.roll_max + REACH_ROLL)
            & (present & planes.valid[j])[..., None])
    flank = np.mod(order, flanks.teeth)[..., None] * 2 + (side > 0)

    def flat(a):
        return np.broadcast_to(a, shape)[pick]

    return ContactSet(
        row=flat(np.arange(start.shape[0])[:, None, None]), normal_x=flat(normal[..., 0]),
        normal_y=flat(normal[..., 1]), normal_z=flat(normal[..., 2]), offset=flat(planes.offset[j]),
        chi_offset=flat(chi), side=flat(side), stiffness=flat(stiffness_N_per_mm / flanks.face_width_mm),
        flank=flat(flank))


@dataclass(frozen=True, eq=False)
class ContactState:
    """The contact at Gauss nodes along the flanks' loaded intervals, flat arrays (n_node,).

    row, flank: the node's position and pinion flank (as ContactSet); penetration δ (mm),
    force f (N, the node's weight of the line load), slope df/dδ (N/mm) and ∂δ/∂(w, φ, θ, s).
    """

    row: np.ndarray
    flank: np.ndarray
    penetration_mm: np.ndarray
    force_N: np.ndarray
    slope_N_per_mm: np.ndarray
    gradient: tuple

    @classmethod
    def of_nodes(cls, row, flank, x_mm, penetration_mm, force_N, slope_N_per_mm, gradient):
        """From arrays (m, k) of k nodes on each of m intervals, whose positions and pinion
        flanks are row and flank (m,)."""
        def flat(a):
            return np.broadcast_to(a, x_mm.shape).ravel()

        k = x_mm.shape[1]
        return cls(np.repeat(row, k), np.repeat(flank, k), flat(penetration_mm), flat(force_N),
                   flat(slope_N_per_mm), tuple(flat(g) for g in gradient))


def flank_pose(contacts: ContactSet, pose: np.ndarray) -> FlankPose:
    """The flanks of ``contacts`` against their rolled planes at poses (n_pos, 4) = (w, φ, θ, s)."""
    # One cos/sin per position, spread to its flanks.
    cos_sin = (np.cos(pose[:, ROLL])[contacts.row], np.sin(pose[:, ROLL])[contacts.row])
    nx, nz = rolled_normal(contacts.normal_x, contacts.normal_z, cos_sin=cos_sin)
    return FlankPose(nx, contacts.normal_y, nz, contacts.offset, pose[contacts.row, THETA] + contacts.chi_offset,
                     contacts.side, pose[contacts.row, S], pose[contacts.row, W])


def contact_state(contacts: ContactSet, flanks: PinionFlanks, pose: np.ndarray, exponent: float,
                  nodes: int = 4) -> ContactState:
    """The flanks' contact at poses (n_pos, 4), integrated along the face by ``nodes`` Gauss
    nodes on each loaded interval of each piece (flank_line)."""
    at = flank_pose(contacts, pose)
    pieces = face_pieces(flanks, at)
    intervals = loaded_intervals(flanks, at, pieces).reshape(-1, 2)
    # Most pieces touch nothing (a fifth are loaded at a production equilibrium): only the others get nodes.
    loaded = np.flatnonzero(intervals[:, 1] > intervals[:, 0])
    owner = loaded // pieces.shape[1]
    x, weight = gauss_nodes(intervals[loaded], nodes)
    part = at.take(owner)
    delta, _, _, y, z, _ = part.at(flanks, x)
    force, slope = contact_force(delta, contacts.stiffness[owner, None] * weight, exponent)
    gradient = penetration_gradient(flanks, part.normal_x[:, None], part.normal_y[:, None], part.normal_z[:, None],
                                    x, y, z, part.yoke_mm[:, None])
    return ContactState.of_nodes(contacts.row[owner], contacts.flank[owner], x, delta, force, slope, gradient)


def balance(contacts: ContactSet, state: ContactState, pose: np.ndarray, free: tuple, preload_N: float,
            rate_N_per_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Residual ∂U/∂q (n_pos, 3) and stiffness matrix (n_pos, 3, 3) in the free coordinates.

    Units: N for w and s rows, N·mm for φ and θ rows (per mm and per rad of q).
    """
    n_pos, k = pose.shape[0], len(free)
    grad = [np.broadcast_to(state.gradient[c], state.force_N.shape) for c in free]
    residual = np.empty((n_pos, k))
    jacobian = np.empty((n_pos, k, k))
    for a in range(k):
        residual[:, a] = np.bincount(state.row, state.force_N * grad[a], n_pos)
        weighted = state.slope_N_per_mm * grad[a]
        for b in range(a, k):
            jacobian[:, a, b] = jacobian[:, b, a] = np.bincount(state.row, weighted * grad[b], n_pos)
    residual[:, 0] += preload_N + rate_N_per_mm * pose[:, W]
    jacobian[:, 0, 0] += rate_N_per_mm
    return residual, jacobian


def flank_forces(contacts: ContactSet, state: ContactState, n_pos: int, teeth: int) -> np.ndarray:
    """Normal force on each pinion flank, N, (n_pos, teeth, 2) with [..., 0] L and [..., 1] R."""
    index = state.row * (2 * teeth) + state.flank
    return np.bincount(index, state.force_N, n_pos * 2 * teeth).reshape(n_pos, teeth, 2)
