"""The contact lines of the rigid perfect mesh, and the ripple they alone explain
(docs/models.md, "Seed benchmark: the perfect rack").

With nothing compressed, each pinion flank touches its rack plane along a line
across the face width wherever the tangency of a face-width station
(pinion_surface.contact_roll) lies on the active profile (flank_line's middle piece). In a helical mesh the
total line length changes as the pinion turns unless the overlap ratio ε_β is
a whole number, and the lines' load has a moment about the rack axis that
changes too. Give every millimetre of line the same stiffness (K_flank
spread over the face width, as the multibody model does) and solve the linear
balance of yoke travel, roll and pinion angle on those lines only: that is the
multibody model's stiff limit without its Newton iteration, its edge contacts
at the tip and form circles, or its contact-set changes, so what it predicts
is the mesh-stiffness variation of the lines' geometry and nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody.contact import penetration_gradient
from rackqc.physics.multibody.equilibrium import FREE, ROLL, THETA, ContactState, S, W, balance, contact_set, flank_pose
from rackqc.physics.multibody.flank_line import face_pieces, gauss_nodes
from rackqc.physics.multibody.pinion_surface import PinionFlanks
from rackqc.physics.multibody.rack_flanks import SIDES, rack_flank_planes
from rackqc.physics.roll import BENCH_ROLL_PER_BODY_ROLL


@dataclass(frozen=True, eq=False)
class ContactLines:
    """Per rack position: contact-line length (n, 2) of the L and R flanks, mm; and the
    line-contact model's yoke travel (n,), µm, and roll (n,), deg (bench reading)."""

    length_mm: np.ndarray
    yoke_um: np.ndarray
    roll_deg: np.ndarray


def perfect_contact_lines(product: Product, flanks: PinionFlanks, s_mm: np.ndarray,
                          stiffness_N_per_mm: float) -> ContactLines:
    """Contact lines of the rigid perfect mesh at rack positions s (mm), and the rack's linear
    response to the yoke preload carried on them alone (rack drive: pinion angle free)."""
    s_mm = np.asarray(s_mm, dtype=float)
    planes = rack_flank_planes(product, RackGeometry.perfect(product))
    reference = planes.position_mm.size // 2
    pose = np.zeros((s_mm.size, 4))
    pose[:, S] = s_mm
    pose[:, THETA] = (s_mm - planes.position_mm[reference]) / flanks.pitch_radius_mm
    contacts = contact_set(planes, flanks, pose, reference, stiffness_N_per_mm)
    at = flank_pose(contacts, pose)
    # The contact line is the active profile's piece: δ = 0 all along it, rigid and perfect.
    line = face_pieces(flanks, at)[:, 1]
    x, weight = gauss_nodes(line, 2)
    _, _, _, y, z, _ = at.at(flanks, x)
    gradient = penetration_gradient(flanks, at.normal_x[:, None], at.normal_y[:, None], at.normal_z[:, None], x,
                                    y, z, 0.0)
    # Nothing is compressed yet (force 0); the lines' stiffness K_flank / b per mm, nothing off them.
    # One Newton step from there is the whole linear solution (two nodes integrate it exactly).
    lines = ContactState.of_nodes(contacts.row, contacts.flank, x, 0.0, 0.0, contacts.stiffness[:, None] * weight,
                                  gradient)
    free = FREE["rack_drive"]
    residual, matrix = balance(contacts, lines, pose, free, product.yoke.preload_N,
                               product.yoke.spring_rate_N_per_mm)
    q = -np.linalg.solve(matrix, residual[..., None])[..., 0]
    length = np.stack([np.bincount(contacts.row, (line[:, 1] - line[:, 0]) * (contacts.side == side), s_mm.size)
                       for side in SIDES], axis=-1)
    return ContactLines(length, q[:, free.index(W)] * 1000.0,
                        BENCH_ROLL_PER_BODY_ROLL * np.degrees(q[:, free.index(ROLL)]))
