"""What the CMM's stated uncertainty lets through to the bench: the expected per-space σ_s.

A CMM report is the rack plus the machine's measurement error; the model turns every space's
values into that space's yoke travel and roll (seed eq. 12-16), so an error of the report reaches
the bench as one error per space (``noise.py``). With U the expanded uncertainty (k = 2) of each
characteristic (``rackqc.config.CMM_UNCERTAINTY``, per CMM in ``rackqc.toml``), each value measured
independently with σ = U/2, the expected variance of a space's value v is

    σ_v² = Σ_k (∂v/∂x_k · U_k/2)²

over the space's characteristics x_k (helix L and R, pressure angle L and R, pitch, over-ball),
the sensitivities taken from the analytical model by central differences (a space's values depend
on its own characteristics only). σ_s expected is the RMS of σ_v over the spaces. The multibody
model is judged against the same figure: its sensitivities to the report are the analytical
model's to first order.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping

import numpy as np

from rackqc.config import CMM_UNCERTAINTY
from rackqc.domain.product import Product
from rackqc.physics.analytical import per_space_values
from rackqc.physics.geometry import RackGeometry

#: Characteristic kind -> the RackGeometry fields it measures (each an independent measurement).
FIELDS = {"HELIX": ("helix_l_deg", "helix_r_deg"), "PRESS": ("press_l_deg", "press_r_deg"),
          "PITCH": ("pitch_um",), "OVERBALL": ("overball_dev_mm",)}
#: Bench channel -> the per-space value of the model it interpolates.
PER_SPACE = {"yoke_position": "cdv_total_um", "rack_roll": "roll_exact_deg"}


def expected_space_sigma(product: Product, rack: RackGeometry,
                         uncertainty: Mapping[str, float] | None = None) -> dict[str, float]:
    """Per channel (yoke µm, roll deg): the σ_s the CMM's uncertainty explains (module docstring).

    uncertainty: U (k = 2) per kind, contract units (HELIX, PRESS deg; PITCH µm; OVERBALL mm).
    """
    u = CMM_UNCERTAINTY | dict(uncertainty or {})
    variance = {ch: np.zeros(rack.n_spaces) for ch in PER_SPACE}
    for kind, names in FIELDS.items():
        sigma = u[kind] / 2.0
        for name in names:
            for ch, value in _sensitivity(product, rack, name, sigma).items():
                variance[ch] += (value * sigma) ** 2
    return {ch: float(np.sqrt(np.nanmean(v))) for ch, v in variance.items()}


def prediction_space_values(product: Product, rack: RackGeometry) -> dict[str, np.ndarray]:
    """Per channel (yoke µm, roll deg), the model's value of each tooth space of the report: what the
    prediction interpolates along the stroke, and what carries the CMM's error of σ_s per space."""
    values = per_space_values(product, rack)
    return {ch: np.asarray(getattr(values, f), float) for ch, f in PER_SPACE.items()}


def _sensitivity(product: Product, rack: RackGeometry, name: str, step: float) -> dict[str, np.ndarray]:
    """∂(per-space value)/∂(field ``name``), per space, by a central difference of ``step``."""
    base = np.asarray(getattr(rack, name), float)
    up = per_space_values(product, replace(rack, **{name: base + step}))
    down = per_space_values(product, replace(rack, **{name: base - step}))
    return {ch: (np.asarray(getattr(up, f), float) - np.asarray(getattr(down, f), float)) / (2 * step)
            for ch, f in PER_SPACE.items()}
