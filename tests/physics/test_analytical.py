"""The analytical chain of seed §5: one gear set, a population, and one real bench file."""

import math
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.analytical import AnalyticalModel, predict_population, stack_racks
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.prediction import Prediction

DATA = Path(__file__).parents[1] / "data"
PRODUCT = read_product(DATA / "products" / "RP7-M20.toml")
MODEL = AnalyticalModel(PRODUCT)
MU = 0.06 + 0.08 / math.cos(math.radians(20))              # yoke + mesh friction per N of yoke load
PERFECT_FORCE = 35 + MU * 900                              # 165.6208 N
TO_TORQUE = PRODUCT.travel_per_rev_mm / (2 * math.pi) / 1000  # N -> N·m, 48.93479 mm / 2π


def _kinematics(positions, direction=1):
    s = np.asarray(positions, dtype=float)
    return Kinematics(np.arange(s.size) * 0.01, s, np.full(s.size, direction), s * 360 / 48.93)


def _random_racks(n, seed=11):
    rng = np.random.default_rng(seed)
    base = RackGeometry.perfect(PRODUCT)
    return [base.with_changes(position_mm=base.position_mm + rng.normal(0, 0.003, 25),
                              helix_l_deg=base.helix_l_deg + rng.normal(0, 0.02, 25),
                              helix_r_deg=base.helix_r_deg + rng.normal(0, 0.02, 25),
                              press_l_deg=base.press_l_deg + rng.normal(0, 0.1, 25),
                              press_r_deg=base.press_r_deg + rng.normal(0, 0.1, 25),
                              pitch_um=np.r_[0.0, rng.normal(0, 4, 24)],
                              overball_dev_mm=rng.normal(0, 0.004, 25)) for _ in range(n)]


def test_perfect_rack_predicts_no_yoke_travel_no_roll_and_the_friction_force():
    kin = Kinematics.rack_drive(PRODUCT)                   # ±75 mm, inside the spaces at ±83.9 mm
    pred = MODEL.predict(RackGeometry.perfect(PRODUCT), kin)
    assert isinstance(pred, Prediction)
    assert np.array_equal(pred.yoke_position_um, np.zeros(kin.time_s.size))
    assert np.array_equal(pred.rack_roll_deg, np.zeros(kin.time_s.size))
    assert pred.rack_force_N == pytest.approx(kin.direction * PERFECT_FORCE, rel=1e-12)
    assert pred.pinion_torque_Nm == pytest.approx(kin.direction * PERFECT_FORCE * TO_TORQUE, rel=1e-12)
    assert set(pred.channels()) == {"yoke_position", "rack_roll", "rack_force", "pinion_torque"}
    assert pred.channels()["rack_force"] is pred.rack_force_N


def test_one_helix_error_shows_at_its_space_and_fades_to_the_neighbours():
    rack = RackGeometry.perfect(PRODUCT)
    helix_r = rack.helix_r_deg.copy()
    helix_r[6] = 26.02                                     # HELIX_R_07
    rack = rack.with_changes(helix_r_deg=helix_r)
    y = rack.position_mm
    # eq. 14 (see test_roll): φ_07 = -0.0305711°; eq. 16 (see test_centre_distance): lead 5.274778 µm
    phi = math.degrees((math.tan(math.radians(26)) - math.tan(math.radians(26.02)))
                       / (math.tan(math.radians(20)) * (1 / math.cos(math.radians(26))
                                                        + 1 / math.cos(math.radians(26.02)))))
    lead = 22 * math.tan(math.radians(0.01)) / (2 * math.tan(math.radians(20))) * 1000
    s = [y[4], y[5], (y[5] + y[6]) / 2, y[6], y[6] + 0.25 * (y[7] - y[6]), y[7], y[8]]
    pred = MODEL.predict(rack, _kinematics(s, direction=-1))
    weights = np.array([0, 0, 0.5, 1, 0.75, 0, 0])
    assert pred.rack_roll_deg == pytest.approx(weights * phi, rel=1e-9, abs=1e-15)
    assert pred.yoke_position_um == pytest.approx(weights * lead, rel=1e-9, abs=1e-12)
    # at space 07 the spring is 5.274778 µm more compressed: 900 + 250 * 0.005274778 = 901.3187 N
    assert pred.rack_force_N[3] == pytest.approx(-(35 + MU * (900 + 250 * lead / 1000)), rel=1e-12)
    assert pred.per_space.roll_exact_deg[6] == pytest.approx(phi, rel=1e-12)
    assert np.count_nonzero(pred.per_space.roll_exact_deg) == 1
    assert np.count_nonzero(pred.per_space.cdv_total_um) == 1


def test_outside_the_measured_spaces_the_prediction_is_nan():
    pred = MODEL.predict(RackGeometry.perfect(PRODUCT), _kinematics([-90.0, 0.0, 90.0]))
    for values in pred.channels().values():
        assert np.isnan(values[[0, 2]]).all() and not np.isnan(values[1])


def test_population_call_equals_a_loop_of_single_calls():
    racks = _random_racks(7)
    kin = Kinematics.rack_drive(PRODUCT, rate_hz=20)
    population = predict_population(PRODUCT, racks, kin, chunk_sets=3)  # blocks of 3, 3, 1
    assert population.rack_force_N.shape == (7, kin.time_s.size)
    assert population.per_space.cdv_total_um.shape == (7, 25)
    for i, rack in enumerate(racks):
        single = MODEL.predict(rack, kin)
        for name, values in single.channels().items():
            assert np.allclose(population.channels()[name][i], values, rtol=1e-12, atol=1e-12), name
        assert np.allclose(population.per_space.roll_exact_deg[i], single.per_space.roll_exact_deg)
    # stacked arrays instead of a list, and through the model object: the same
    stacked = MODEL.predict_population(stack_racks(racks), kin)
    assert np.array_equal(stacked.yoke_position_um, population.yoke_position_um)


def test_population_with_one_run_per_gear_set():
    racks = _random_racks(3, seed=2)
    # different strokes, the same number of samples
    kins = [Kinematics.rack_drive(PRODUCT, stroke_mm=70 + i, speed_mm_s=5 * (70 + i) / 70, rate_hz=10)
            for i in range(3)]
    population = predict_population(PRODUCT, racks, kins)
    for i in range(3):
        single = MODEL.predict(racks[i], kins[i])
        assert np.allclose(population.rack_roll_deg[i], single.rack_roll_deg, rtol=1e-12, atol=1e-15)
        assert np.allclose(population.rack_force_N[i], single.rack_force_N, rtol=1e-12)


def _read_bench_csv(path):
    with open(path, encoding="utf-8") as f:
        lines = [line for line in f if not line.startswith("#")]
    names = [col.split(" [")[0] for col in lines[0].strip().split(",")]
    data = np.loadtxt(lines[1:], delimiter=",")
    return dict(zip(names, data.T))


def test_rack_force_magnitude_matches_a_real_bench_run():
    # GS26-00002 rack drive: force in N, ≈ 165-170 N each way. Its rack's CMM
    # data changes the force by < 1 N (spring 250 N/mm * ~15 µm * MU), so the
    # drawing's rack is enough to check the friction model's magnitude.
    bench = _read_bench_csv(DATA / "bench" / "GS26-00002_rack_drive.csv")
    s = bench["rack_position"]
    direction = np.sign(np.gradient(s))
    kin = Kinematics(bench["time"], s, direction, bench["pinion_angle"])
    pred = MODEL.predict(RackGeometry.perfect(PRODUCT), kin)
    moving = direction != 0
    measured = bench["rack_force"][moving]
    assert np.median(np.abs(measured)) == pytest.approx(np.median(np.abs(pred.rack_force_N[moving])), rel=0.02)
    assert np.mean(np.sign(measured) == np.sign(pred.rack_force_N[moving])) > 0.99
