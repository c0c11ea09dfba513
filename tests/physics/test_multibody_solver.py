"""Multibody model: how the positions are solved does not change what is solved
(docs/models.md, "Cost" and "Roll on production racks")."""

from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.multibody import MultibodyModel
from rackqc.physics.multibody.contact import CHORD_FACET_MM
from rackqc.physics.multibody.equilibrium import FREE, contact_set
from rackqc.physics.multibody.model import ROLL_EXPLANATION, start_poses
from rackqc.physics.multibody.rack_flanks import rack_flank_planes
from rackqc.sample_data.racks import scattered_rack

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
KIN = Kinematics.rack_drive(PRODUCT, stroke_mm=60.0, speed_mm_s=10.0, rate_hz=100.0)
RACK = scattered_rack(PRODUCT, np.random.default_rng(6))           # production scatter, the largest spike


@pytest.fixture(scope="module")
def runs():
    warm = MultibodyModel(PRODUCT).solve(RACK, KIN)
    # The solver as it was before issue 15: blocks of 256 positions, each from the analytical
    # start, the balances by numpy.
    cold = MultibodyModel(PRODUCT, warm_strides=(1,), chunk_positions=256, kernel="numpy").solve(RACK, KIN)
    return warm, cold


def test_the_fast_solver_finds_the_equilibria_the_old_one_found_at_every_position(runs):
    # On production racks the equilibrium is unique at every position: the spikes of the roll are
    # not the solver picking one of two states (docs/models.md, "Roll on production racks").
    warm, cold = runs
    assert warm.converged.all() and cold.converged.all()
    assert np.abs(warm.prediction.rack_roll_deg - cold.prediction.rack_roll_deg).max() < 1e-5
    assert np.abs(warm.prediction.yoke_position_um - cold.prediction.yoke_position_um).max() < 1e-4
    # The force to the Newton tolerance (1e-6 of the 900 N preload in each balance).
    assert np.abs(warm.prediction.rack_force_N - cold.prediction.rack_force_N).max() < 5e-3


@pytest.mark.parametrize("drive, facet, exponent", [
    ("rack_drive", CHORD_FACET_MM, 1.0), ("pinion_drive", None, 1.0), ("rack_drive", None, 1.5),
], ids=["rack_drive-chord_facets", "pinion_drive-per_flank", "rack_drive-exponent_1.5"])
def test_the_compiled_kernel_evaluates_the_balances_the_numpy_path_does(drive, facet, exponent):
    # Newton's evaluate(q, rows) both ways, at poses a few µm and 0.02° off the start (so that
    # contacts open and close), for every other position (as Newton asks once some converged).
    model = MultibodyModel(PRODUCT, facet_size_mm=facet, exponent=exponent)
    flanks, planes = model.flanks(), rack_flank_planes(PRODUCT, RACK)
    s = np.arange(-30.0, 30.0, 0.37)
    reference = planes.position_mm.size // 2
    start = start_poses(model, planes, flanks, RACK, s, reference, drive)
    contacts = contact_set(planes, flanks, start, reference, model.flank_stiffness_N_per_mm)
    free = FREE[drive]
    q = start[:, free] + np.random.default_rng(1).normal(0.0, [2e-3, 3e-4, 3e-4], (s.size, 3))
    rows = np.arange(0, s.size, 2)
    compiled = model._kernel_evaluate(flanks, contacts, start, free)(q[rows], rows)
    reference_values = model._numpy_evaluate(flanks, contacts, start, free)(q[rows], rows)
    assert np.abs(reference_values[0]).max() > 1.0                      # contacts carry load there
    for mine, theirs in zip(compiled, reference_values):
        assert mine == pytest.approx(theirs, rel=1e-8, abs=1e-9 * np.abs(theirs).max())


def test_a_warm_start_needs_a_third_of_the_iterations(runs):
    # The lever that pays besides one batch: the passes after the first start from their
    # solved neighbours (median 3 iterations, against 9 from the analytical start).
    warm, cold = runs
    assert np.median(warm.iterations) <= 4 < 8 <= np.median(cold.iterations)


def test_the_spikes_are_resolved_by_the_stroke_step_not_made_by_it():
    # Each position is its own solve: the roll at 5 µm steps across the steepest spike is
    # continuous (steps shrink with the step), and the 0.1 mm samples lie on it.
    model = MultibodyModel(PRODUCT)
    coarse = np.arange(-28.9, -28.5, 0.1)
    fine = np.arange(-28.9, -28.5 + 1e-9, 0.005)
    kin = lambda s: Kinematics(np.arange(s.size) * 0.01, s, np.ones(s.size, int),  # noqa: E731
                               s * 360 / PRODUCT.travel_per_rev_mm)
    roll_fine = model.predict(RACK, kin(fine)).rack_roll_deg
    roll_finer = model.predict(RACK, kin(np.arange(-28.9, -28.5 + 1e-9, 0.0025))).rack_roll_deg
    assert np.ptp(roll_fine) > 0.03                                   # a spike is there
    assert np.abs(np.diff(roll_finer)).max() < 0.6 * np.abs(np.diff(roll_fine)).max()
    assert model.predict(RACK, kin(coarse)).rack_roll_deg == pytest.approx(roll_fine[::20][:coarse.size], abs=1e-6)


def test_the_roll_explanation_names_the_physics_in_plant_words():
    sentences = [s for s in ROLL_EXPLANATION.split(". ") if s]
    assert 3 <= len(sentences) <= 6
    assert "two consecutive rack vanes" in ROLL_EXPLANATION and "deg" in ROLL_EXPLANATION


@pytest.mark.parametrize("drive", ["rack_drive", "pinion_drive"])
def test_the_compiled_newton_takes_the_python_newtons_steps(drive):
    # kernel "numba" runs Newton, its line search and the state at the solution compiled; "balances"
    # is the path before it (solver.newton in Python on the same compiled balances, the state at the
    # solution by numpy). Same iterates, so the same equilibria bit for bit on a production-scatter
    # rack. The forces at the solution come from the kernel's integration instead of numpy's: a
    # penetration of µm computed from plane offsets of 16 mm carries ~1e-15 mm of rounding, which
    # the stiff mesh (K_flank / b = 2.5e7 N/mm²) makes 1e-7 N on a flank, so the two agree to
    # ~1e-9 of a flank's load and the drive load, a difference of flank loads, to a few µN
    # (8e-9 of the rack force over 43 runs of a generated plant; docs/performance.md).
    kin = KIN if drive == "rack_drive" else Kinematics.pinion_drive(PRODUCT, stroke_mm=60.0)
    new = MultibodyModel(PRODUCT).solve(RACK, kin, drive)
    old = MultibodyModel(PRODUCT, kernel="balances").solve(RACK, kin, drive)
    assert new.converged.all() and np.array_equal(new.converged, old.converged)
    assert np.array_equal(new.iterations, old.iterations)
    for mine, theirs in ((new.rack_position_mm, old.rack_position_mm), (new.pinion_angle_deg, old.pinion_angle_deg),
                         (new.prediction.yoke_position_um, old.prediction.yoke_position_um),
                         (new.prediction.rack_roll_deg, old.prediction.rack_roll_deg)):
        assert np.abs(mine - theirs).max() <= 1e-9 * np.abs(theirs).max()
    for mine, theirs in ((new.tooth_force_N, old.tooth_force_N), (new.normal_force_N, old.normal_force_N),
                         (new.prediction.rack_force_N, old.prediction.rack_force_N),
                         (new.prediction.pinion_torque_Nm, old.prediction.pinion_torque_Nm)):
        assert np.abs(mine - theirs).max() <= 2e-8 * np.abs(theirs).max()
    assert np.abs(new.mesh_drive_N - old.mesh_drive_N).max() < 1e-5                      # N
    assert np.abs(new.potential_Nmm - old.potential_Nmm).max() <= 1e-10 * np.abs(old.potential_Nmm).max()
