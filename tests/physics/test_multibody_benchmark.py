"""Seed §4.4, the perfect rack: what its residual yoke and roll ripple is (docs/models.md,
"Seed benchmark: the perfect rack").

The default reading of the seed's K (per node of chord facets) meets the
benchmark; read as the stiffness of one whole flank it does not. What remains
there is not the integration along the face nor the Newton tolerance: it is the
mesh-stiffness variation of the helical mesh's contact lines, which a linear
line-contact model of the rigid mesh (contact_lines.py) reproduces in the stiff
limit, and which vanishes from the yoke when the overlap ratio is a whole number.
"""

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody import MultibodyModel
from rackqc.physics.multibody.contact import CHORD_FACET_MM
from rackqc.physics.multibody.contact_lines import perfect_contact_lines

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
K_SEED = 3.45e6                                            # N/mm, seed Table 2
PER_FLANK = None                                           # facet_size_mm: K of one whole flank
P_T = PRODUCT.transverse_pitch_mm
S = np.arange(-P_T / 2, P_T / 2, 0.02)                     # one mesh cycle: the ripple repeats every pitch


def _with_face_width(width_mm):
    return PRODUCT.model_copy(update={"rack": PRODUCT.rack.model_copy(update={"face_width_mm": width_mm})})


def _kin(s, product=PRODUCT):
    return Kinematics(s * 0, s, np.ones(s.size, int), s * 360 / product.travel_per_rev_mm)


@lru_cache(maxsize=None)
def _perfect(nodes=4, stiffness=K_SEED, tolerance=1e-6, face_width_mm=None, facet=PER_FLANK):
    product = PRODUCT if face_width_mm is None else _with_face_width(face_width_mm)
    kin = _kin(S, product)
    model = MultibodyModel(product, nodes=nodes, stiffness_N_per_mm=stiffness, tolerance=tolerance,
                           facet_size_mm=facet)
    return model.predict(RackGeometry.perfect(product), kin)


def _ptp(pred):
    return np.ptp(pred.yoke_position_um), np.ptp(pred.rack_roll_deg)


def test_the_default_reading_meets_the_benchmark_and_one_node_per_flank_does_not():
    # K per node of chord facets: the flank is b / h = 147 times stiffer than the seed's K read per
    # whole flank, and the ripple 147 times smaller; so are 1 mm facets, by 22 (docs/models.md).
    facet = CHORD_FACET_MM
    assert MultibodyModel(PRODUCT).flank_stiffness_N_per_mm == pytest.approx(
        K_SEED * PRODUCT.rack.face_width_mm / facet)
    yoke, roll = _ptp(_perfect(facet=facet))
    assert yoke < 0.1 / 10 and roll < 1e-4 / 5
    assert (yoke, roll) == pytest.approx(_ptp(_perfect(stiffness=K_SEED * PRODUCT.rack.face_width_mm / facet)))
    assert max(np.array(_ptp(_perfect(facet=1.0))) / (0.1, 1e-4)) < 1.0
    per_flank = np.array(_ptp(_perfect()))
    assert (per_flank > (0.1, 1e-4)).all()
    assert per_flank / (yoke, roll) == pytest.approx(PRODUCT.rack.face_width_mm / facet, rel=0.3)


def test_the_ripple_is_neither_the_node_count_nor_the_newton_tolerance():
    # Twice the Gauss nodes, or a residual 10^4 times smaller, leave it where it is.
    yoke, roll = _ptp(_perfect())
    assert _ptp(_perfect(nodes=8)) == pytest.approx((yoke, roll), rel=1e-6)
    assert _ptp(_perfect(tolerance=1e-10)) == pytest.approx((yoke, roll), rel=1e-3)
    # The measured figures docs/models.md quotes for one node per flank.
    assert yoke == pytest.approx(0.172, abs=0.005) and roll == pytest.approx(1.16e-3, abs=0.05e-3)


def test_in_the_stiff_limit_the_ripple_is_the_contact_lines_stiffness_variation():
    stiffness = 100 * K_SEED
    flanks = MultibodyModel(PRODUCT).flanks()
    lines = perfect_contact_lines(PRODUCT, flanks, S, stiffness)
    # A helical mesh with ε_β = 1.53: the total line length changes by 16 % over a pitch.
    length = lines.length_mm.sum(axis=1)
    assert 0.14 < np.ptp(length) / length.mean() < 0.18
    multibody = _perfect(stiffness=stiffness)
    for line_model, channel in ((lines.yoke_um, multibody.yoke_position_um),
                                (lines.roll_deg, multibody.rack_roll_deg)):
        assert np.ptp(channel) == pytest.approx(np.ptp(line_model), rel=0.04)
        assert np.corrcoef(channel, line_model)[0, 1] > 0.999
    # At the seed's K per flank the tip and form edges take load before and after their lines
    # do, which smooths the entry: the ripple is a quarter below the line model's.
    seed_lines = perfect_contact_lines(PRODUCT, flanks, S, K_SEED)
    seed = _perfect()
    assert 0.7 < np.ptp(seed.yoke_position_um) / np.ptp(seed_lines.yoke_um) < 0.85
    assert 0.65 < np.ptp(seed.rack_roll_deg) / np.ptp(seed_lines.roll_deg) < 0.8


def test_a_whole_overlap_ratio_removes_the_yoke_ripple_but_not_the_roll():
    # ε_β = 2: the contact lines' total length is constant, the lines' moment about the rack axis is not.
    width = 2 * math.pi * PRODUCT.rack.normal_module_mm / math.sin(math.radians(PRODUCT.rack.helix_angle_deg))
    product = _with_face_width(width)
    lines = perfect_contact_lines(product, MultibodyModel(product).flanks(), S, K_SEED)
    length = lines.length_mm.sum(axis=1)
    assert np.ptp(length) / length.mean() < 1e-9
    yoke, roll = _ptp(_perfect(face_width_mm=width))
    assert yoke < 0.1 / 3                                   # the benchmark's 0.1 µm, met
    assert roll > 1e-4 * 10                                 # the benchmark's 1e-4 deg, not met
