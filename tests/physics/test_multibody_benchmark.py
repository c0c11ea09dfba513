"""Seed §4.4, the perfect rack: what its residual yoke and roll ripple is (docs/models.md,
"Seed benchmark: the perfect rack").

The ripple is not the sampling of the flanks nor the Newton tolerance: it is the
mesh-stiffness variation of the helical mesh's contact lines, which a linear
line-contact model of the rigid mesh (contact_lines.py) reproduces in the stiff
limit, and which vanishes from the yoke when the overlap ratio is a whole number.
"""

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from pipeline.ingest.product import read_product
from pipeline.physics.geometry import RackGeometry
from pipeline.physics.kinematics import Kinematics
from pipeline.physics.multibody import MultibodyModel
from pipeline.physics.multibody.contact import CHORD_FACET_MM
from pipeline.physics.multibody.contact_lines import perfect_contact_lines

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
K_SEED = 3.45e6                                            # N/mm, seed Table 2
P_T = PRODUCT.transverse_pitch_mm
S = np.arange(-P_T / 2, P_T / 2, 0.02)                     # one mesh cycle: the ripple repeats every pitch


def _with_face_width(width_mm):
    return PRODUCT.model_copy(update={"rack": PRODUCT.rack.model_copy(update={"face_width_mm": width_mm})})


def _kin(s, product=PRODUCT):
    return Kinematics(s * 0, s, np.ones(s.size, int), s * 360 / product.travel_per_rev_mm)


@lru_cache(maxsize=None)
def _perfect(points=256, stiffness=K_SEED, tolerance=1e-6, face_width_mm=None):
    product = PRODUCT if face_width_mm is None else _with_face_width(face_width_mm)
    kin = _kin(S, product)
    model = MultibodyModel(product, points=points, stiffness_N_per_mm=stiffness, tolerance=tolerance)
    return model.predict(RackGeometry.perfect(product), kin)


def _ptp(pred):
    return np.ptp(pred.yoke_position_um), np.ptp(pred.rack_roll_deg)


def test_the_ripple_is_neither_the_flank_sampling_nor_the_newton_tolerance():
    # Twice the points per flank, or a residual 10^4 times smaller, leave it where it is.
    yoke, roll = _ptp(_perfect())
    assert _ptp(_perfect(points=128)) == pytest.approx((yoke, roll), rel=0.02)
    assert _ptp(_perfect(tolerance=1e-10)) == pytest.approx((yoke, roll), rel=1e-3)
    # The measured figures docs/models.md quotes: over the benchmark's 0.1 µm and 1e-4 deg.
    assert yoke == pytest.approx(0.172, abs=0.005) and roll == pytest.approx(1.16e-3, abs=0.05e-3)


def test_in_the_stiff_limit_the_ripple_is_the_contact_lines_stiffness_variation():
    stiffness = 100 * K_SEED
    flanks = MultibodyModel(PRODUCT, points=256).flanks()
    lines = perfect_contact_lines(PRODUCT, flanks, S, stiffness)
    # A helical mesh with ε_β = 1.53: the total line length changes by 16 % over a pitch.
    length = lines.length_mm.sum(axis=1)
    assert 0.14 < np.ptp(length) / length.mean() < 0.19
    multibody = _perfect(stiffness=stiffness)
    for line_model, channel in ((lines.yoke_um, multibody.yoke_position_um),
                                (lines.roll_deg, multibody.rack_roll_deg)):
        assert np.ptp(channel) == pytest.approx(np.ptp(line_model), rel=0.08)
        assert np.corrcoef(channel, line_model)[0, 1] > 0.99
    # At the seed's K the tip and form edges take load before and after their lines do,
    # which smooths the entry: the ripple is a quarter below the line model's.
    seed_lines = perfect_contact_lines(PRODUCT, flanks, S, K_SEED)
    seed = _perfect()
    assert 0.65 < np.ptp(seed.yoke_position_um) / np.ptp(seed_lines.yoke_um) < 0.85
    assert 0.6 < np.ptp(seed.rack_roll_deg) / np.ptp(seed_lines.roll_deg) < 0.8


def test_a_whole_overlap_ratio_removes_the_yoke_ripple_but_not_the_roll():
    # ε_β = 2: the contact lines' total length is constant, the lines' moment about the rack axis is not.
    width = 2 * math.pi * PRODUCT.rack.normal_module_mm / math.sin(math.radians(PRODUCT.rack.helix_angle_deg))
    product = _with_face_width(width)
    lines = perfect_contact_lines(product, MultibodyModel(product, points=256).flanks(), S, K_SEED)
    length = lines.length_mm.sum(axis=1)
    assert np.ptp(length) / length.mean() < 0.01
    yoke, roll = _ptp(_perfect(points=64, face_width_mm=width))
    assert yoke < 0.1 / 3                                   # the benchmark's 0.1 µm, met
    assert roll > 1e-4 * 10                                 # the benchmark's 1e-4 deg, not met


def test_read_per_node_on_fine_facets_the_benchmark_is_met_and_the_mesh_turns_stiff():
    # K per node on 0.15 mm facets (RecurDyn's reading, the chord facet): the flank is 147 times
    # stiffer, the ripple 147 times smaller, under the benchmark's 0.1 µm and 1e-4 deg.
    facet = CHORD_FACET_MM
    assert MultibodyModel(PRODUCT, facet_size_mm=facet).flank_stiffness_N_per_mm == pytest.approx(
        K_SEED * PRODUCT.rack.face_width_mm / facet)
    yoke, roll = _ptp(MultibodyModel(PRODUCT, facet_size_mm=facet).predict(RackGeometry.perfect(PRODUCT), _kin(S)))
    assert yoke < 0.1 / 10 and roll < 1e-4 / 3
    stiffer = K_SEED * PRODUCT.rack.face_width_mm / facet
    assert (yoke, roll) == pytest.approx(_ptp(_perfect(points=64, stiffness=stiffer)))


def test_on_fine_facets_the_rocking_roll_needs_more_points_than_the_default():
    # What stops the per-node reading from being the default (docs/models.md): a raised space
    # rocks the stiff rack in a step a few hundredths of a millimetre wide, whose place moves
    # with the strips; 64 -> 128 points moves the roll signature by far more than 2 % of its peak.
    rack = RackGeometry.perfect(PRODUCT)
    values = rack.overball_dev_mm.copy()
    values[12] = 0.005
    raised = rack.with_changes(overball_dev_mm=values)
    kin = _kin(np.arange(rack.position_mm[12] - 2 * P_T, rack.position_mm[12] + 2 * P_T, 0.05))
    signature = {}
    for points in (64, 128):
        model = MultibodyModel(PRODUCT, points=points, facet_size_mm=CHORD_FACET_MM)
        signature[points] = model.predict(raised, kin).rack_roll_deg - model.predict(rack, kin).rack_roll_deg
    change = np.abs(signature[64] - signature[128]).max() / np.abs(signature[128]).max()
    assert change > 0.1
