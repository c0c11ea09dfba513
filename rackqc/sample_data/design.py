"""The drawing the sample plant builds to: the product, its nominal CMM values and tolerances."""

from __future__ import annotations

import math

import numpy as np

from rackqc.domain.product import Product, parse_product

#: The plant's gear design (the same drawing as the example files).
DEFAULT_PRODUCT_TOML = """\
[product]
id = "RP7-M20"
[rack]
normal_module_mm = 2.0
normal_pressure_angle_deg = 20.0
helix_angle_deg = 26.0
face_width_mm = 22.0
diameter_mm = 26.0
back_to_root_mm = 19.0
dedendum_mm = 2.5
tooth_spaces = 25
ball_diameter_mm = 3.5
[pinion]
teeth = 7
helix_angle_deg = 26.0
[yoke]
preload_N = 900.0
spring_rate_N_per_mm = 250.0
[friction]
yoke_mu = 0.06
bush_force_N = 35.0
mesh_mu = 0.08
[limits]
yoke_clearance_max_um = 100.0
rack_force_N = [150.0, 350.0]
pinion_torque_Nm = [0.8, 2.0]
roll_pp_max_deg = 0.12
iso1328_grade_max = 8
"""

DEFAULT_PRODUCT: Product = parse_product(DEFAULT_PRODUCT_TOML, "rackqc.sample_data.design")

#: Drawing tolerances of the rack characteristics, ± about the nominal (unit of the kind).
TOLERANCES = {"HELIX": 0.05, "PRESS": 0.2, "PITCH": 12.0, "OVERBALL": 0.03}
#: Upper limit of the flank form deviation (µm); form has no lower limit.
FORM_MAX_UM = 8.0


def space_positions_mm(product: Product) -> np.ndarray:
    """Nominal axial positions of the tooth-space centres (mm), centred on y = 0."""
    n = product.rack.tooth_spaces
    return (np.arange(n) - (n - 1) / 2) * product.transverse_pitch_mm


def overball_nominal_mm(product: Product) -> float:
    """Nominal over-ball dimension M (mm) from the rack back, seed §5.2.1.

    M = K − (π m_n − s')/(2 tan α_n) + d_p/2 · (1 + 1/sin α_n), with the pitch
    line at K = BRTR + h_f from the back and the tooth thickness s' = π m_n / 2.
    """
    r = product.rack
    alpha = math.radians(r.normal_pressure_angle_deg)
    thickness = math.pi * r.normal_module_mm / 2
    return (r.back_to_root_mm + r.dedendum_mm
            - (math.pi * r.normal_module_mm - thickness) / (2 * math.tan(alpha))
            + r.ball_diameter_mm / 2 * (1 + 1 / math.sin(alpha)))
