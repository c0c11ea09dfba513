"""Multibody model of seed §4: benchmark, single-error racks against the analytical model, equilibrium.

Comparison with the analytical model (docs/models.md, "Multibody model"):
the *signature* of an error is the model's output for the rack with the error
minus its output for the perfect rack, over the stroke within two pitches of
the error; its *peak* is the value of largest magnitude there. The analytical
model's perfect rack gives zero, so its signature is its output.
"""

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody import MultibodyModel, MultibodyResult
from rackqc.physics.multibody.contact import CHORD_FACET_MM
from rackqc.physics.prediction import Prediction
from rackqc.physics.roll import BENCH_ROLL_PER_BODY_ROLL
from rackqc.sample_data.racks import scattered_rack

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
PERFECT = RackGeometry.perfect(PRODUCT)
Y = PERFECT.position_mm
P_T = PRODUCT.transverse_pitch_mm
K_SEED = 3.45e6                                            # N/mm, seed Table 2
#: The seed's K read as that of one whole flank (the compliant mesh of docs/models.md);
#: the default reads it per node of chord facets.
PER_FLANK = None
ANALYTICAL = AnalyticalModel(PRODUCT)


def _kin(s, direction=1):
    s = np.asarray(s, dtype=float)
    return Kinematics(np.arange(s.size) * 0.01, s, np.full(s.size, direction), s * 360 / PRODUCT.travel_per_rev_mm)


def _one(field, space, value):
    values = getattr(PERFECT, field).copy()
    values[space - 1] = value
    return PERFECT.with_changes(**{field: values})


#: name -> (rack, first and last space whose neighbourhood holds the signature)
RACKS = {
    "helix": (_one("helix_r_deg", 7, 26.02), 7, 7),        # HELIX_R_07 = 26.02°
    "helix_double": (_one("helix_r_deg", 7, 26.04), 7, 7),
    "helix_production": (_one("helix_r_deg", 7, 26.008), 7, 7),
    "pitch": (_one("pitch_um", 10, 8.0), 9, 10),            # PITCH_10 = +8 µm: between spaces 09 and 10
    "overball": (_one("overball_dev_mm", 13, 0.005), 13, 13),  # OVERBALL_13 = +5 µm
    "overball_low": (_one("overball_dev_mm", 13, -0.005), 13, 13),
}


def _window(name, step=0.05):
    _, first, last = RACKS[name]
    return np.arange(Y[first - 1] - 2 * P_T, Y[last - 1] + 2 * P_T, step)


def _peak(values):
    return values[np.argmax(np.abs(values))]


@lru_cache(maxsize=None)
def _signature(name, stiffness=K_SEED, facet=PER_FLANK):
    """Peak yoke (µm) and roll (deg) signatures: (multibody yoke, roll), (analytical yoke, roll)."""
    model = MultibodyModel(PRODUCT, stiffness_N_per_mm=stiffness, facet_size_mm=facet)
    kin = _kin(_window(name))
    mb, ref = model.predict(RACKS[name][0], kin), model.predict(PERFECT, kin)
    an = ANALYTICAL.predict(RACKS[name][0], kin)
    return ((_peak(mb.yoke_position_um - ref.yoke_position_um), _peak(mb.rack_roll_deg - ref.rack_roll_deg)),
            (_peak(an.yoke_position_um), _peak(an.rack_roll_deg)))


@lru_cache(maxsize=None)
def _perfect_run(stiffness=K_SEED, facet=CHORD_FACET_MM):
    return MultibodyModel(PRODUCT, stiffness_N_per_mm=stiffness, facet_size_mm=facet).solve(
        PERFECT, _kin(np.arange(-20, 20, 0.05)))


def test_predict_returns_the_bench_channels_and_solve_the_extras():
    kin = Kinematics.rack_drive(PRODUCT, stroke_mm=10.0, speed_mm_s=10.0, rate_hz=100.0)
    model = MultibodyModel(PRODUCT)
    result = model.solve(PERFECT, kin)
    assert isinstance(result, MultibodyResult) and isinstance(result.prediction, Prediction)
    n = kin.time_s.size
    assert result.prediction.yoke_position_um.shape == (n,) and result.tooth_force_N.shape == (n, 7, 2)
    assert result.prediction.per_space is None
    assert result.converged.all() and result.iterations.max() < 15
    pred = model.predict(PERFECT, kin)
    assert np.array_equal(pred.rack_roll_deg, result.prediction.rack_roll_deg)


def test_seed_benchmark_the_perfect_mesh_gives_negligible_yoke_travel_and_roll():
    """Seed §4.4: the perfect rack and pinion give negligible centre-distance variation and roll,
    read as < 0.1 µm and < 1e-4 deg peak-to-peak. With K read per node of chord facets (the
    default) the mesh is stiff and both are far below: the involute helicoid and the rack
    planes are conjugate, and the mesh is compressed by hundredths of a micrometre."""
    run = _perfect_run()
    assert np.ptp(run.prediction.yoke_position_um) < 0.1 / 10
    assert np.ptp(run.prediction.rack_roll_deg) < 1e-4 / 5
    assert -0.02 < run.prediction.yoke_position_um.mean() < 0.0


def test_read_as_one_node_per_flank_the_perfect_mesh_varies_by_its_compliance():
    """The seed's K as the stiffness of one whole flank: what remains is the mesh-stiffness
    variation of a helical mesh whose contact lines come and go (ε_α 0.80, ε_β 1.54), which
    falls as 1/K and stays under the bench's yoke noise (0.4 µm) and 2e-3 deg, but not under
    the benchmark's limits (docs/models.md, "Seed benchmark")."""
    seed, doubled = _perfect_run(K_SEED, PER_FLANK), _perfect_run(2 * K_SEED, PER_FLANK)
    for channel in ("yoke_position_um", "rack_roll_deg"):
        pp, pp2 = (np.ptp(getattr(r.prediction, channel)) for r in (seed, doubled))
        assert 0.4 < pp2 / pp < 0.65                     # ~1/K: the contact-line ends also move with K
    assert 0.1 < np.ptp(seed.prediction.yoke_position_um) < 0.4
    assert 1e-4 < np.ptp(seed.prediction.rack_roll_deg) < 2e-3
    # The mesh's mean compression under the preload: ~1.3 µm toward the pinion.
    assert -1.6 < seed.prediction.yoke_position_um.mean() < -1.0


def test_single_errors_agree_with_the_analytical_model_in_a_stiff_mesh():
    """In the default stiff mesh (K per node of chord facets) the multibody model reproduces seed
    eq. 15-16 in size (within 20 %) and in sign. The rack body turns by −φ (φ of eq. 4 turns the
    pinion's cylinder in the rack frame); both models report roll in physics.md's reading of φ
    (roll.BENCH_ROLL_PER_BODY_ROLL, docs/models.md "Roll sign")."""
    for name in ("helix", "pitch", "overball", "helix_production"):
        (mb_yoke, mb_roll), (an_yoke, an_roll) = _signature(name, facet=CHORD_FACET_MM)
        assert np.sign(mb_yoke) == np.sign(an_yoke) == 1.0
        assert mb_yoke / an_yoke == pytest.approx(1.0, abs=0.2), name
    for name in ("helix", "helix_production"):
        (_, mb_roll), (_, an_roll) = _signature(name, facet=CHORD_FACET_MM)
        assert np.sign(mb_roll) == np.sign(an_roll)
        assert abs(mb_roll / an_roll) == pytest.approx(1.0, abs=0.2)
    # The transverse pitch misfit lifts by Δp / (2 tan α_t) = cos β of eq. 16's Δp / (2 tan α_n).
    (mb_yoke, _), (an_yoke, _) = _signature("pitch", facet=CHORD_FACET_MM)
    assert mb_yoke / an_yoke == pytest.approx(math.cos(math.radians(26)), abs=0.02)


def test_single_errors_in_the_compliant_mesh():
    """With the seed's K per whole flank: pitch and over-ball within 20 % of the analytical yoke
    travel (their misfit engages whole contact lines)."""
    for name in ("pitch", "overball"):
        (mb_yoke, _), (an_yoke, _) = _signature(name)
        assert np.sign(mb_yoke) == np.sign(an_yoke)
        assert mb_yoke / an_yoke == pytest.approx(1.0, abs=0.2), name


def _lead_ratios(stiffness=K_SEED, name="helix"):
    (mb_yoke, mb_roll), (an_yoke, an_roll) = _signature(name, stiffness)
    return mb_yoke / an_yoke, mb_roll / an_roll


def test_a_lead_error_is_shared_by_the_compliant_mesh_as_the_preload_compression_over_the_misfit_says():
    """The lead error's misfit sits at one face end, on a short piece of contact line, while the
    rest of the lines in mesh carry the preload; the compliant mesh shares it instead of lifting
    the rack by all of it. The ratio to eq. 16 depends only on c = (the mesh's compression under
    the preload) / (eq. 16's misfit): doubling the error is doubling K. Figures of docs/models.md."""
    yoke, roll = _lead_ratios()
    assert yoke == pytest.approx(0.43, abs=0.03) and roll == pytest.approx(0.65, abs=0.04)
    doubled_error, doubled_k = _lead_ratios(name="helix_double"), _lead_ratios(2 * K_SEED)
    assert doubled_error == pytest.approx(doubled_k, abs=0.02)     # the yoke spring's rate aside
    assert yoke < doubled_k[0] < _lead_ratios(10 * K_SEED)[0]
    # Production-size errors (helix σ 0.008°) are misfits below the compression: no contact opens,
    # the response is linear and the multibody lift a constant third of eq. 16's lead term.
    assert _lead_ratios(name="helix_production")[0] == pytest.approx(0.32, abs=0.03)


def test_at_the_space_centre_a_lead_error_is_shared_along_its_own_tooth_not_with_the_neighbours():
    # Every space but 07 lowered out of reach: at y_07 space 07 alone lifts as much as the whole
    # mesh. Two millimetres earlier, where the next tooth shares the mesh, the neighbours lift the
    # rack further, by holding it against the roll the lone space allows.
    rack, _, _ = RACKS["helix"]
    kin = _kin([Y[6] - 2.0, Y[6]])
    model = MultibodyModel(PRODUCT, facet_size_mm=PER_FLANK)

    def alone(r):
        lowered = np.full(r.n_spaces, -0.05)
        lowered[6] = r.overball_dev_mm[6]
        return r.with_changes(overball_dev_mm=lowered)

    full = [model.predict(r, kin) for r in (rack, PERFECT)]
    lone = [model.predict(alone(r), kin) for r in (rack, PERFECT)]
    full_yoke, lone_yoke = (p[0].yoke_position_um - p[1].yoke_position_um for p in (full, lone))
    full_roll, lone_roll = (p[0].rack_roll_deg - p[1].rack_roll_deg for p in (full, lone))
    assert lone_yoke[1] == pytest.approx(full_yoke[1], rel=0.05)
    assert lone_yoke[1] < 0.25 * _signature("helix")[1][0]     # far below eq. 16 with no neighbour
    assert full_yoke[0] > 1.4 * lone_yoke[0] and abs(lone_roll[0]) > 1.5 * abs(full_roll[0])


def test_the_rack_rolls_so_that_the_tight_face_end_gives_way():
    # β_R > β_L: the R flank closes the space at the face end x > 0 (tooth lines run
    # along (cos β, -sin β)); the pinion pushes that end away from it, rolling the rack
    # positively about +y. The mirror error on L rolls it back. Reported roll is in
    # physics.md's reading of the seed's φ, the body's rotation times BENCH_ROLL_PER_BODY_ROLL.
    roll_r = _signature("helix")[0][1]
    assert roll_r / BENCH_ROLL_PER_BODY_ROLL > 0.0
    kin = _kin(_window("helix"))
    model = MultibodyModel(PRODUCT, facet_size_mm=PER_FLANK)
    roll_l = model.predict(_one("helix_l_deg", 7, 26.02), kin).rack_roll_deg - model.predict(PERFECT, kin).rack_roll_deg
    assert _peak(roll_l) == pytest.approx(-roll_r, rel=0.02)


def test_a_low_space_cannot_pull_the_rack_in_while_its_neighbours_hold_it():
    # Eq. 16 takes ΔM signed; in mesh the neighbouring spaces carry the rack when one
    # space is lower, so the dip is smaller than the lift of the same error upward.
    (high, _), _ = _signature("overball")
    (low, _), (an_low, _) = _signature("overball_low")
    assert an_low == pytest.approx(-high / 0.88, rel=0.05)
    assert low < 0 and abs(low) < 0.8 * high


def test_equilibrium_forces_balance_and_the_pinion_follows_the_rack():
    run = _perfect_run()
    sin_a = math.sin(math.radians(20))
    # Radial balance: the flank forces' z components carry the yoke spring.
    assert run.normal_force_N * sin_a == pytest.approx(run.yoke_force_N, rel=3e-3)
    assert np.abs(run.residual[:, 0]).max() < 1e-6 * 900
    assert np.abs(run.residual[:, 1:]).max() < 1e-6 * 900 * 7.79
    assert run.tooth_force_N.sum(axis=(1, 2)) == pytest.approx(run.normal_force_N)
    # Double flank: both sides of the pinion carry half the load; at most four teeth touch.
    assert run.tooth_force_N[..., 0].sum(axis=1) == pytest.approx(run.tooth_force_N[..., 1].sum(axis=1), rel=1e-2)
    assert ((run.tooth_force_N > 0).any(axis=2).sum(axis=1) <= 4).all()
    # Pinion angle: 360° per rack travel per revolution, plus a sub-µm transmission error.
    s = run.rack_position_mm
    slope = np.polyfit(s, run.pinion_angle_deg, 1)[0]
    assert slope == pytest.approx(360.0 / PRODUCT.travel_per_rev_mm, rel=1e-6)
    assert np.abs(run.transmission_error_um).max() < 0.5


def test_an_accumulated_pitch_error_shows_as_a_transmission_error_step():
    rack, kin = RACKS["pitch"][0], _kin(_window("pitch"))
    run = MultibodyModel(PRODUCT).solve(rack, kin)
    te = run.transmission_error_um
    # Spaces 10.. sit 8 µm further on: the free pinion turns 8 µm less to meet them.
    before, after = te[kin.rack_position_mm < Y[8] - P_T], te[kin.rack_position_mm > Y[9] + P_T]
    assert np.median(before) - np.median(after) == pytest.approx(8.0, abs=0.5)


@pytest.mark.parametrize("facet", [PER_FLANK, CHORD_FACET_MM])
def test_pinion_drive_is_the_same_equilibrium_with_the_roles_swapped(facet):
    rack = RACKS["helix"][0]
    model = MultibodyModel(PRODUCT, facet_size_mm=facet)
    rack_drive = model.solve(rack, _kin(_window("helix", 0.2)))
    # Impose the pinion angles the rack drive found; the rack must slide back to its positions.
    s_nominal = Y[12] + np.radians(rack_drive.pinion_angle_deg) * model.flanks().pitch_radius_mm
    pinion_drive = model.solve(rack, _kin(s_nominal), drive="pinion_drive")
    assert pinion_drive.converged.all()
    same = ((np.abs(pinion_drive.rack_position_mm - rack_drive.rack_position_mm) < 1e-4)
            & (np.abs(pinion_drive.prediction.yoke_position_um - rack_drive.prediction.yoke_position_um) < 0.02)
            & (np.abs(pinion_drive.prediction.rack_roll_deg - rack_drive.prediction.rack_roll_deg) < 5e-4))
    # A stiff mesh rocking on a lead error has two equilibria at a few positions (where its
    # support changes diagonal); each drive starts nearer one of them (docs/models.md).
    assert same.all() if facet is PER_FLANK else same.mean() > 0.97
    with pytest.raises(ValueError, match="drive"):
        model.solve(rack, _kin([0.0]), drive="yoke_drive")


def test_rack_force_carries_the_friction_chain_and_the_climb_against_the_yoke():
    model = MultibodyModel(PRODUCT)
    kin = Kinematics.rack_drive(PRODUCT, stroke_mm=10.0, speed_mm_s=10.0, rate_hz=100.0)
    pred = model.predict(PERFECT, kin)
    analytical = ANALYTICAL.predict(PERFECT, kin)
    # Perfect rack: the product's mesh_mu converted to the flank load gives the analytical
    # force, plus a ±0.2 N ripple as the drive rides the mesh-stiffness undulation.
    assert np.mean(pred.rack_force_N - analytical.rack_force_N) == pytest.approx(0.0, abs=0.05)
    assert np.abs(pred.rack_force_N - analytical.rack_force_N).max() < 0.3
    assert pred.pinion_torque_Nm == pytest.approx(pred.rack_force_N * PRODUCT.travel_per_rev_mm / 2 / math.pi
                                                  / 1000, rel=1e-12)
    # A tribometer μ on the flank load instead: 35 + 0.06·900 + 0.08·900/sin 20° = 299.5 N.
    physical = MultibodyModel(PRODUCT, mesh_mu_flank=0.08).predict(PERFECT, kin)
    assert np.median(np.abs(physical.rack_force_N)) == pytest.approx(299.5, abs=0.5)
    # Climbing a tight space compresses the yoke spring and the contacts: the drive load is
    # the equilibrium potential's slope (envelope theorem), zero over the whole climb, and the
    # stiff mesh's climb is the spring's work, preload times the lift of the raised space.
    run = model.solve(RACKS["overball"][0], _kin(_window("overball", 0.005)))
    slope = np.gradient(run.potential_Nmm, run.rack_position_mm)
    assert run.mesh_drive_N[1:-1] == pytest.approx(slope[1:-1], abs=0.02 * np.abs(slope).max())
    climb = np.trapezoid(np.maximum(run.mesh_drive_N, 0.0), run.rack_position_mm)
    lift_mm = np.ptp(run.prediction.yoke_position_um) / 1000
    assert climb == pytest.approx(PRODUCT.yoke.preload_N * lift_mm, rel=0.02)
    work = np.trapezoid(run.mesh_drive_N, run.rack_position_mm)
    assert abs(work) < 0.02 * np.trapezoid(np.abs(run.mesh_drive_N), run.rack_position_mm)


def test_no_prediction_outside_the_spaces_or_next_to_a_missing_value():
    helix = PERFECT.helix_l_deg.copy()
    helix[12] = np.nan                                     # HELIX_L_13 not delivered
    pred = MultibodyModel(PRODUCT).predict(PERFECT.with_changes(helix_l_deg=helix),
                                           _kin([-90.0, Y[0] + 20, -3.0, 0.0, 4.0, 90.0]))
    for values in pred.channels().values():
        assert np.isnan(values[[0, 2, 3, 4, 5]]).all() and np.isfinite(values[1])


def test_newton_converges_everywhere_on_production_racks_because_of_its_line_search(monkeypatch):
    """Where a stiff rack rocks on one patch, plain capped Newton overshoots into the contacts
    it is about to close and cycles; the Armijo line search on the potential stops it."""
    import rackqc.physics.multibody.solver as solver

    kin = Kinematics.rack_drive(PRODUCT, stroke_mm=75.0, speed_mm_s=10.0, rate_hz=100.0)
    racks = [scattered_rack(PRODUCT, np.random.default_rng(seed)) for seed in (0, 1)]     # production CMM scatter
    model = MultibodyModel(PRODUCT)
    assert all(model.solve(rack, kin).converged.all() for rack in racks)
    monkeypatch.setattr(solver, "SEARCH_FROM", 10 ** 6)
    assert sum((~model.solve(rack, kin).converged).sum() for rack in racks) > 10
