"""Multibody roll on production racks: what its narrow spikes are (docs/models.md, "Roll on
production racks"; issue 15 part 2)."""

from pathlib import Path

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody import MultibodyModel
from rackqc.sample_data.racks import SPACE_SCATTER, scattered_rack

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
Y = RackGeometry.perfect(PRODUCT).position_mm
REFERENCE = Y.size // 2                                  # the space of pinion tooth 0 at θ = 0


def _rack(kinds=tuple(SPACE_SCATTER)):
    """Production rack 6 (the largest spike of docs/img/multibody_production_roll.py), with the
    scatter of ``kinds`` only."""
    sigma = {k: (v if k in kinds else 0.0) for k, v in SPACE_SCATTER.items()}
    return scattered_rack(PRODUCT, np.random.default_rng(6), sigma)


def _kin(s):
    s = np.asarray(s, dtype=float)
    return Kinematics(np.arange(s.size) * 0.01, s, np.ones(s.size, int), s * 360 / PRODUCT.travel_per_rev_mm)


def _load_N(run, k, space, side):
    """Normal force on the pinion flank meshing with ``space`` (1-based) and rack flank side 0 L / 1 R."""
    return run.tooth_force_N[k, (space - 1 - REFERENCE) % PRODUCT.pinion.teeth, side]


def test_the_steepest_spike_is_the_load_handed_from_one_space_to_the_next():
    run = MultibodyModel(PRODUCT).solve(_rack(), _kin([-29.2, -28.7, -28.5]))
    roll = run.prediction.rack_roll_deg
    # Before: the stiff rack rests on space 08's L flank and space 09's R flank; after, on 08 L
    # and 10 R; in between, while 09 R lets go, it rolls out by five times the swing either side.
    assert _load_N(run, 0, 9, 1) > 1000 and _load_N(run, 0, 10, 1) < 1
    assert _load_N(run, 2, 10, 1) > 1000 and _load_N(run, 2, 9, 1) < 1
    assert min(_load_N(run, k, 8, 0) for k in range(3)) > 1000
    assert roll[1] < -0.04 and abs(roll[0]) < 0.01 and abs(roll[2]) < 0.02
    assert run.prediction.yoke_position_um[2] - run.prediction.yoke_position_um[0] > 5.0


def test_pitch_and_over_ball_scatter_roll_the_rack_where_eq_15_has_no_roll():
    s = np.arange(-60.0, 60.0, 0.1)
    model = MultibodyModel(PRODUCT)
    rack = _rack(("PITCH", "OVERBALL"))
    assert np.ptp(AnalyticalModel(PRODUCT).predict(rack, _kin(s)).rack_roll_deg) < 1e-9
    rocking = model.predict(rack, _kin(s)).rack_roll_deg - model.predict(RackGeometry.perfect(PRODUCT), _kin(s)).rack_roll_deg
    assert np.ptp(rocking) > 0.04


def test_a_spike_widens_as_the_mesh_softens():
    # The same hand-over at 5 µm steps: its steepest roll change falls with the stiffness,
    # from the nearly rigid default to K per whole flank and a tenth of it.
    s = np.arange(-29.3, -28.1, 0.005)
    slopes = [np.abs(np.diff(MultibodyModel(PRODUCT, **options).predict(_rack(), _kin(s)).rack_roll_deg)).max() / 0.005
              for options in ({}, {"facet_size_mm": None}, {"facet_size_mm": None, "stiffness_N_per_mm": 3.45e5})]
    assert slopes[0] > 1.0 and slopes[0] > 10 * slopes[1] > 20 * slopes[2]
