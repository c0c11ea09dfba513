"""Rack force and pinion torque from the yoke load (docs/physics.md, "Rack force").

Seed §4.3: the bush slides with a constant force, the yoke liner with a
friction proportional to the yoke spring load, and the mesh, the largest
contribution, with a friction on the normal tooth force the yoke load
produces. Quasi-static: no speed dependence, the sign follows the motion.
"""

from __future__ import annotations

import numpy as np

_MM_PER_UM = 1e-3
_M_PER_MM = 1e-3


def yoke_force_N(cdv_um, preload_N, spring_rate_N_per_mm):
    """Yoke spring force along the stroke, N (docs/physics.md "Rack force"; seed §2, Fig. 4).

    F_yoke = preload + spring_rate · (ΔCD(s) − min ΔCD), with ΔCD(s) the
    centre-distance variation along the stroke in µm (last axis = samples),
    preload in N and spring rate in N/mm. The minimum is taken over the stroke
    of each gear set (last axis, NaN ignored): the preload is the spring load
    where the rack sits closest to the pinion; wherever a space pushes the rack
    out further, the spring is compressed by the difference.
    """
    cdv = np.asarray(cdv_um, dtype=float)
    # fmin ignores NaN (samples outside the measured spaces) without warning.
    cdv_min = np.fmin.reduce(cdv, axis=-1, keepdims=True)
    return (cdv - cdv_min) * (spring_rate_N_per_mm * _MM_PER_UM) + preload_N


def rack_force_N(direction, yoke_force, bush_force_N, yoke_mu, mesh_mu, pressure_angle_deg):
    """Force the drive needs to move the rack, N, positive pushing toward +y
    (docs/physics.md "Rack force"; seed §3.2, §4.3).

    F = sign(v) · (F_bush + μ_yoke · F_yoke + μ_mesh · F_yoke / cos α_n)

    direction: sign of the rack velocity v (+1 toward +y, −1 back, 0 at rest
    gives 0); yoke_force F_yoke in N; bush_force_N in N; yoke_mu and mesh_mu
    dimensionless; pressure_angle_deg the nominal normal pressure angle α_n in
    deg. μ_mesh acts on F_yoke / cos α_n, the tooth load as docs/physics.md
    reads it (docs/models.md discusses this factor).
    """
    # Both frictions are proportional to the yoke load: one coefficient for both.
    mu_total = yoke_mu + mesh_mu / np.cos(np.radians(pressure_angle_deg))
    resisting = yoke_force * mu_total + bush_force_N
    return np.sign(direction) * resisting


def pinion_torque_Nm(rack_force_N, travel_per_rev_mm):
    """Pinion torque that moves the rack against the rack force, N·m
    (docs/physics.md "Rack force"; seed §3.3).

    T = F · travel / (2π), with F in N and the rack travel per pinion
    revolution in mm (z_pinion · π m_n / cos β, docs/physics.md): the
    effective pitch radius of the pinion.
    """
    return rack_force_N * (travel_per_rev_mm / (2.0 * np.pi) * _M_PER_MM)
