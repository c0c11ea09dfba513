"""Rack force and pinion torque from the multibody equilibrium (seed §4.3; docs/models.md,
"Multibody model").

The equilibrium is frictionless (quasi-static: friction changes the bench's
loads, not, to first order, where the bodies sit); friction is added on the
loads the equilibrium found, through the chain of friction.py:

- bush: the constant sliding force;
- yoke liner: μ_yoke on the yoke spring force of the solved yoke travel;
- mesh: Coulomb friction on the flank normal forces the contacts carry, the
  better physics than the analytical model's estimate F_yoke / cos α_n of the
  tooth load (a double-flank balance gives Σ f = F_yoke / sin α_n, and the
  model knows where each flank actually carries);
- the conservative mesh load: ∂U/∂s, the push the drive needs to move the
  rack against the yoke spring as a tight space lifts it (zero on average).

The torque is the force times the pinion's effective pitch radius
(friction.pinion_torque_Nm), as in the analytical chain.
"""

from __future__ import annotations

import math

import numpy as np

from rackqc.domain.product import Product
from rackqc.physics.friction import pinion_torque_Nm, rack_force_N


def flank_friction_mu(product: Product) -> float:
    """Mesh Coulomb coefficient on the flank normal forces, from the product's mesh_mu.

    The product's mesh_mu is set for the analytical reading μ · F_yoke / cos α_n
    (docs/physics.md), which is where the bench examples put it (165.6 N
    predicted, 165.8 N measured on GS26-00002). The flank normal forces sum
    to F_yoke / sin α_n, so the same friction force on them takes
    μ_flank = mesh_mu · tan α_n (0.029 for mesh_mu 0.08, α_n 20°); with
    mesh_mu itself on them a perfect RP7-M20 rack would need 299.5 N. A
    coefficient measured on a tribometer goes to MultibodyModel(mesh_mu_flank=...).
    """
    return product.friction.mesh_mu * math.tan(math.radians(product.rack.normal_pressure_angle_deg))


def drive_force_N(product: Product, direction, yoke_force_N, flank_normal_N, mesh_drive_N, mu_flank):
    """Rack force (N, positive pushing toward +y) and pinion torque (N·m) of the drive.

    direction: sign of the motion (+1 toward +y); yoke_force_N: yoke spring
    force; flank_normal_N: sum of the flank normal forces; mesh_drive_N: the
    conservative mesh load ∂U/∂s (N); mu_flank: Coulomb coefficient on the
    flank normal forces. F = sign(v) (F_bush + μ_yoke F_yoke + μ_flank Σf) + ∂U/∂s.
    """
    fr = product.friction
    alpha = product.rack.normal_pressure_angle_deg
    # Bush and liner as the analytical chain; the mesh term on its own load (no
    # yoke-load estimate): rack_force_N with the flank load as its "load" and
    # no bush.
    friction = (rack_force_N(direction, yoke_force_N, fr.bush_force_N, fr.yoke_mu, 0.0, alpha)
                + rack_force_N(direction, flank_normal_N, 0.0, mu_flank, 0.0, alpha))
    force = friction + np.asarray(mesh_drive_N, dtype=float)
    return force, pinion_torque_Nm(force, product.travel_per_rev_mm)
