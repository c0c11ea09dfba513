"""Multibody model: the integration along the face converges (docs/models.md, "Multibody model")."""

from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody import MultibodyModel
from rackqc.physics.multibody.contact import CHORD_FACET_MM

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
PERFECT = RackGeometry.perfect(PRODUCT)
Y, P_T = PERFECT.position_mm, PRODUCT.transverse_pitch_mm


def _one(field, space, value):
    values = getattr(PERFECT, field).copy()
    values[space - 1] = value
    return PERFECT.with_changes(**{field: values})


def _kin(s):
    return Kinematics(np.arange(s.size) * 0.01, s, np.ones(s.size, int), s * 360 / PRODUCT.travel_per_rev_mm)


@pytest.mark.parametrize("facet", [CHORD_FACET_MM, None], ids=["chord_facets", "per_flank"])
@pytest.mark.parametrize("rack, first, last", [
    (_one("helix_r_deg", 7, 26.02), 7, 7),
    (_one("pitch_um", 10, 8.0), 9, 10),
    (_one("overball_dev_mm", 13, 0.005), 13, 13),
], ids=["HELIX_R_07", "PITCH_10", "OVERBALL_13"])
def test_halving_the_node_spacing_changes_the_channels_by_far_less_than_2_percent(rack, first, last, facet):
    """The default 4 Gauss nodes per loaded interval against 8: the whole signature along the
    stroke (not only its peak) moves by less than 0.2 % of its peak (issue 3 allows 2 %), yoke
    and roll alike, in the stiff mesh (where a rack rocks on patches a millimetre long) as in
    the compliant one. The face is not sampled (flank_line), so nothing else is discretised."""
    kin = _kin(np.arange(Y[first - 1] - 2 * P_T, Y[last - 1] + 2 * P_T, 0.05))
    signatures = []
    for nodes in (4, 8):
        model = MultibodyModel(PRODUCT, nodes=nodes, facet_size_mm=facet)
        with_error, perfect = model.predict(rack, kin), model.predict(PERFECT, kin)
        signatures.append([with_error.yoke_position_um - perfect.yoke_position_um,
                           with_error.rack_roll_deg - perfect.rack_roll_deg])
    for coarse, fine in zip(*signatures):
        assert np.abs(coarse - fine).max() < 0.002 * np.abs(fine).max()


def test_the_mesh_stiffness_does_not_depend_on_the_node_count():
    # The nodes integrate one line load: the rack's compression under the preload, the mean
    # over a mesh cycle, is the same with 2 nodes per interval as with 16.
    kin = _kin(np.arange(0.0, P_T, 0.05))
    means = [MultibodyModel(PRODUCT, nodes=n, facet_size_mm=None).predict(PERFECT, kin).yoke_position_um.mean()
             for n in (2, 16)]
    assert means[0] == pytest.approx(means[1], rel=1e-4)
