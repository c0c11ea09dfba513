"""The synthetic plant: deterministic, complete, readable by the real readers, and physical.

The plant files are read back with rackqc.pipeline.ingest's readers and compared with
the analytical model, so these tests check the physics of the generator, not
hard-coded numbers.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.effects.base import EffectContext
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms
from rackqc.pipeline.ingest.calypso import read_calypso
from rackqc.pipeline.ingest.dfq import read_dfq
from rackqc.sample_data.bench import nominal_kinematics
from rackqc.sample_data.design import DEFAULT_PRODUCT, overball_nominal_mm
from rackqc.sample_data.plant import generate_plant
from rackqc.sample_data.racks import CMM_SCATTER

SEED = 11
N_SETS = 150


@pytest.fixture(scope="session")
def plant(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plant_runout")
    generate_plant(out, N_SETS, SEED, hidden=("pinion_runout",))
    return out


@pytest.fixture(scope="session")
def plain_plant(tmp_path_factory) -> Path:
    """Same seed, nothing hidden."""
    out = tmp_path_factory.mktemp("plant_plain")
    generate_plant(out, N_SETS, SEED)
    return out


@pytest.fixture(scope="session")
def truth(plant) -> dict:
    return json.loads((plant / "truth.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def cmm(plant) -> pd.DataFrame:
    """Every CMM value of the plant, as the readers deliver them, with the file it came from."""
    frames = []
    for path in sorted((plant / "inbox" / "cmm").iterdir()):
        if path.name.endswith(".dfq"):
            frames.append(read_dfq(path).values.assign(file=f"cmm/{path.name}"))
        elif path.name.endswith("_chr.txt"):
            frames.append(read_calypso(path).values.assign(file=f"cmm/{path.name}"))
    return pd.concat(frames, ignore_index=True)


def read_run(path: Path):
    return read_bench_tdms(path) if path.suffix == ".tdms" else read_bench_csv(path)


def kinematics_of(run) -> Kinematics:
    d = run.data
    return Kinematics(d.time.to_numpy(), d.rack_position.to_numpy(), d.direction.to_numpy(),
                      d.pinion_angle.to_numpy())


def rack_drive_runs(truth, limit=None):
    runs = [(gs, run) for gs, g in truth["gear_sets"].items() for run in g["runs"] if run["test"] == "rack_drive"]
    return runs[:limit]


def true_rack(truth, serial) -> RackGeometry:
    t = truth["racks"][serial]["true"]
    n = len(t["helix_l_deg"])
    pos = (np.arange(n) - (n - 1) / 2) * DEFAULT_PRODUCT.transverse_pitch_mm
    return RackGeometry(pos, *(np.array(t[k]) for k in ("helix_l_deg", "helix_r_deg", "press_l_deg",
                                                         "press_r_deg", "pitch_um", "overball_dev_mm")))


# --- layout and truth -------------------------------------------------------------------

def test_truth_sits_beside_the_inbox_and_accounts_for_every_file(plant, truth):
    inbox = plant / "inbox"
    assert (plant / "truth.json").is_file() and not list(inbox.rglob("truth.json"))
    files = {p.relative_to(inbox).as_posix() for p in inbox.rglob("*") if p.is_file()}
    listed = {f for g in truth["gear_sets"].values() for f in g["files"]}
    hdrs = {f for f in files if f.endswith("_hdr.txt")}
    assert listed <= files
    assert files - listed - hdrs == {"products/RP7-M20.toml"}
    assert read_product(inbox / "products" / "RP7-M20.toml") == DEFAULT_PRODUCT
    assert truth["seed"] == SEED and truth["n_sets"] == N_SETS == len(truth["gear_sets"])
    assert truth["hidden"] == ["pinion_runout"]


def test_truth_lists_the_hidden_effect_parameters_per_file(truth):
    effect = BUILTIN_EFFECTS["pinion_runout"]()
    for gs, g in truth["gear_sets"].items():
        assert set(g["effects"]) == {"pinion_runout"}
        assert 5.0 <= g["effects"]["pinion_runout"]["e"] <= 20.0
        for run in g["runs"]:
            params = run["effects"]["pinion_runout"]
            assert set(params) == {p.name for p in effect.parameters}
            # the file frame is the assembly frame moved by the file's pinion offset
            expected = effect.shift_pinion_zero(g["effects"]["pinion_runout"], run["offsets"]["pinion_angle"])
            assert params["e"] == pytest.approx(expected["e"])
            assert np.cos(np.radians(params["psi"] - expected["psi"])) == pytest.approx(1.0, abs=1e-9)
            assert set(run["noise"]) and set(run["offsets"]) >= {"pinion_angle"}
            assert run["cmm_file"] in g["files"] and run["file"] in g["files"]


def test_generate_plant_is_deterministic_for_a_seed(tmp_path):
    def snapshot(out):
        generate_plant(out, 12, 5, hidden=("pinion_pitch", "thermal_drift"))
        return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}

    first, again = snapshot(tmp_path / "a"), snapshot(tmp_path / "b")
    assert first == again
    generate_plant(tmp_path / "c", 12, 6, hidden=("pinion_pitch", "thermal_drift"))
    assert (tmp_path / "c" / "truth.json").read_bytes() != first["truth.json"]


def test_unknown_hidden_effect_and_a_full_inbox_are_refused(tmp_path, plant):
    with pytest.raises(ValueError, match="unknown hidden effect"):
        generate_plant(tmp_path, 2, 1, hidden=("gremlins",))
    with pytest.raises(FileExistsError):
        generate_plant(plant, 2, 1)


# --- files: readable, and every variant of the contract ---------------------------------

def test_every_bench_file_reads_with_the_real_readers_and_matches_truth(plant, truth):
    samples = {test: len(k.time_s) for test, k in nominal_kinematics(DEFAULT_PRODUCT).items()}
    for gs, g in truth["gear_sets"].items():
        for run in g["runs"]:
            got = read_run(plant / "inbox" / run["file"])
            assert (got.meta.gear_set_serial, got.meta.rack_serial, got.meta.pinion_serial) == \
                   (gs, g["rack_serial"], g["pinion_serial"])
            assert got.meta.test == run["test"] and got.meta.station == run["station"]
            assert got.meta.start_time.isoformat() == run["start_time"]
            assert len(got.data) == samples[run["test"]]


def test_cmm_reports_read_back_as_true_rack_plus_small_scatter(cmm, truth):
    assert cmm.rack_serial.nunique() == N_SETS
    n_reports = cmm.groupby(["rack_serial", "file", "measured_at"]).ngroups
    assert n_reports == sum(len(r["reports"]) for r in truth["racks"].values())
    deviations = {"HELIX": [], "PITCH": [], "OVERBALL": []}
    for serial, rack in list(truth["racks"].items())[:40]:
        for report in rack["reports"]:
            rows = cmm[(cmm.rack_serial == serial) & (cmm.file == report["file"])
                       & (cmm.measured_at == pd.Timestamp(report["measured_at"]))]
            measured = RackGeometry.from_cmm(rows, DEFAULT_PRODUCT)
            true = true_rack(truth, serial)
            ok = np.ones(true.n_spaces, bool)
            for bad in (report["gross_error"], report["invalid_key"] and {"key": report["invalid_key"]}):
                if bad:
                    ok[int(bad["key"][-2:]) - 1] = False
            deviations["HELIX"] += list((measured.helix_l_deg - true.helix_l_deg)[ok])
            deviations["PITCH"] += list((measured.pitch_um - true.pitch_um)[ok][1:])
            deviations["OVERBALL"] += list((measured.overball_dev_mm - true.overball_dev_mm)[ok])
    for kind, values in deviations.items():
        assert np.std(values) == pytest.approx(CMM_SCATTER[kind], rel=0.15), kind
    nominal = cmm[cmm.kind == "OVERBALL"].nominal.unique()
    assert np.allclose(nominal, overball_nominal_mm(DEFAULT_PRODUCT), atol=1e-6)


def test_some_racks_are_measured_twice_and_some_sets_tested_twice(truth, cmm):
    twice = [s for s, r in truth["racks"].items() if len(r["reports"]) == 2]
    assert twice
    for serial in twice:
        assert cmm[cmm.rack_serial == serial].measured_at.nunique() == 2
    retested = [g for g in truth["gear_sets"].values() if len(g["runs"]) > 2]
    assert retested and all(g["runs"][2]["attempt"] == 2 for g in retested)
    # the report to use is the latest before the run
    for g in truth["gear_sets"].values():
        reports = truth["racks"][g["rack_serial"]]["reports"]
        for run in g["runs"]:
            before = [r for r in reports if r["measured_at"] < run["start_time"]]
            assert run["cmm_file"] == max(before, key=lambda r: r["measured_at"])["file"]


def test_files_use_every_variant_of_the_contract(plant):
    inbox = plant / "inbox"
    dfq = {p.name: p.read_bytes() for p in (inbox / "cmm").glob("*.dfq")}
    assert any(b.startswith(b"\xef\xbb\xbf") for b in dfq.values())                       # UTF-8 with BOM
    assert any(not b.startswith(b"\xef\xbb\xbf") and b"\xc2\xb5" not in b and b"\xb5m" in b
               for b in dfq.values())                                                    # cp1252 µ
    assert any(re.search(rb"K2142/\d+ um\n", b) and not b.startswith(b"\xef\xbb\xbf")
               for b in dfq.values())                                                    # UTF-8 no BOM, um
    assert any(b"\xc2\xb0" in b for b in dfq.values())                                   # ° in UTF-8
    assert any(b"\r\n" in b for b in dfq.values()) and any(b"\r\n" not in b for b in dfq.values())
    assert any(b"K0001/1 " in b for b in dfq.values()) and any(b"\x0f" in b for b in dfq.values())
    assert any(b"K0001/1 " in b and b"\x0f" in b for b in dfq.values())                  # forms mixed
    assert any(b"K0006/0 " in b and b"K0008/0 " in b for b in dfq.values())
    assert any(b"K2101/1 -83,888210" in b for b in dfq.values())                         # decimal comma
    assert any(b" FORM_L_01" in b for b in dfq.values())                                 # optional kind
    fields = {len(cell.split(b"\x14")) for b in dfq.values() for line in b.splitlines() if b"\x0f" in line
              for cell in line.split(b"\x0f")}
    assert fields == {3, 10}                                                             # trailing fields left out
    assert max(b.count(b"K0014/0 ") + b.count(b"K0014/1 ") for b in dfq.values()) > 1   # many racks a file

    chr_files = sorted((inbox / "cmm").glob("*_chr.txt"))
    headers = {p.read_bytes().split(b"\r\n")[0] for p in chr_files}
    assert {len(h.split(b"\t")) for h in headers} == {35, 36}                             # with/without unit
    assert all(p.read_bytes().count(b"\r\n") == p.read_bytes().count(b"\n") for p in chr_files)
    has_hdr = [p.with_name(p.name.replace("_chr.txt", "_hdr.txt")).exists() for p in chr_files]
    assert any(has_hdr) and not all(has_hdr)

    bench = inbox / "bench"
    assert {p.name.split("_", 1)[1] for p in bench.glob("*.tdms")} >= {"rack_drive.tdms", "pinion_drive.tdms"}
    columns = {next(line for line in p.read_text(encoding="utf-8").splitlines() if not line.startswith("#"))
               for p in bench.glob("*.csv")}
    units = {c.split(" [")[1].rstrip("]") for line in columns for c in line.split(",")}
    assert units >= {"deg", "arcmin", "mrad", "um", "µm", "mm", "N", "kN", "N*m", "Nm"}


def test_every_bench_log_names_its_pinions_lot_and_the_lots_follow_each_other(plant, truth):
    from rackqc.pipeline.ingest.readers import registry

    lots = [truth["gear_sets"][s]["pinion_lot"] for s in sorted(truth["gear_sets"])]
    assert len(set(lots)) >= 2 and all(lots)
    runs = [r for s in sorted(truth["gear_sets"])[:6] for r in truth["gear_sets"][s]["runs"]]
    for run in runs:                                            # both formats carry it as written
        path = plant / "inbox" / run["file"]
        read = registry().by_kind("bench_tdms" if path.suffix == ".tdms" else "bench_csv").read(path, keymap=None)
        assert read.meta.pinion_lot == truth["gear_sets"][read.meta.gear_set_serial]["pinion_lot"]
    # Pinions are taken lot after lot: a lot, once left, never comes back.
    changes = [lot for k, lot in enumerate(lots) if k == 0 or lot != lots[k - 1]]
    assert len(changes) == len(set(changes))


def test_pinion_angle_wraps_on_rack_drive_and_counts_on_in_pinion_drive(plant, truth):
    for gs, run in [(gs, r) for gs, g in list(truth["gear_sets"].items())[:10] for r in g["runs"]]:
        path = plant / "inbox" / run["file"]
        if path.suffix == ".csv":
            lines = path.read_text(encoding="utf-8").splitlines()
            row = next(k for k, line in enumerate(lines) if not line.startswith("#"))     # the column row
            raw = np.loadtxt(path, delimiter=",", comments="#", skiprows=row + 1)
            names = lines[row].split(",")
            theta = raw[:, names.index("pinion_angle [deg]")]
        else:
            from nptdms import TdmsFile
            theta = TdmsFile.read(path)["Bench"]["Pinion angle"][:]
        if run["test"] == "rack_drive":
            assert theta.min() >= 0.0 and theta.max() < 360.0 and np.sum(np.diff(theta) < -180) >= 2
        else:
            assert np.all(np.diff(theta) > 0) and theta[-1] - theta[0] > 1000.0


# --- physics of the signals -------------------------------------------------------------

def test_plain_bench_signal_is_model_of_true_rack_plus_offset_plus_noise(plain_plant):
    truth = json.loads((plain_plant / "truth.json").read_text(encoding="utf-8"))
    model = AnalyticalModel(DEFAULT_PRODUCT)
    for gs, run in rack_drive_runs(truth, limit=12):
        got = read_run(plain_plant / "inbox" / run["file"])
        predicted = model.predict(true_rack(truth, truth["gear_sets"][gs]["rack_serial"]), kinematics_of(got))
        pred = predicted.channels()
        for channel, resolution in (("yoke_position", 0.0), ("rack_roll", truth["roll_resolution_deg"])):
            residual = got.data[channel].to_numpy() - pred[channel] - run["offsets"][channel]
            assert abs(residual.mean()) < 4 * run["noise"][channel] / np.sqrt(len(residual)) + resolution
            expected = np.hypot(run["noise"][channel], resolution / np.sqrt(12))
            assert residual.std() == pytest.approx(expected, rel=0.1), channel
        force = got.data.rack_force.to_numpy() - pred["rack_force"]
        assert force.std() == pytest.approx(run["noise"]["rack_force"], rel=0.1)


def test_yoke_residual_follows_the_hidden_runout(plant, truth, cmm):
    """Bench yoke − analytical prediction (from the CMM report) − offset correlates with e·cos(θ + ψ)."""
    model = AnalyticalModel(DEFAULT_PRODUCT)
    correlations = []
    for gs, run in rack_drive_runs(truth, limit=30):
        g = truth["gear_sets"][gs]
        got = read_run(plant / "inbox" / run["file"])
        rows = cmm[(cmm.rack_serial == g["rack_serial"]) & (cmm.file == run["cmm_file"])]
        rows = rows[rows.measured_at == rows.measured_at.max()] if rows.measured_at.nunique() > 1 else rows
        rack = RackGeometry.from_cmm(rows, DEFAULT_PRODUCT)
        kin = kinematics_of(got)
        residual = (got.data.yoke_position.to_numpy() - model.predict(rack, kin).channels()["yoke_position"]
                    - run["offsets"]["yoke_position"])
        p = run["effects"]["pinion_runout"]
        runout = p["e"] * np.cos(np.radians(kin.pinion_angle_deg + p["psi"]))
        ok = np.isfinite(residual)
        correlations.append(np.corrcoef(residual[ok], runout[ok])[0, 1])
        # and the fitted amplitude is the true one: project on cos and sin of the file's angle
        theta = np.radians(kin.pinion_angle_deg[ok])
        design = np.column_stack([np.cos(theta), np.sin(theta), np.ones(ok.sum())])
        a, b, _ = np.linalg.lstsq(design, residual[ok], rcond=None)[0]
        assert np.hypot(a, b) == pytest.approx(p["e"], abs=1.5)
    assert min(correlations) > 0.9


def test_hidden_effect_is_the_only_difference_from_the_plain_plant(plant, plain_plant, truth):
    effect = for_product(BUILTIN_EFFECTS["pinion_runout"], DEFAULT_PRODUCT)
    for gs, run in rack_drive_runs(truth, limit=20):
        with_effect = read_run(plant / "inbox" / run["file"])
        without = read_run(plain_plant / "inbox" / run["file"])
        kin = kinematics_of(with_effect)
        ctx = EffectContext(kinematics=kin, product=DEFAULT_PRODUCT, rack=RackGeometry.perfect(DEFAULT_PRODUCT))
        expected = effect.contribution(ctx, run["effects"]["pinion_runout"])["yoke_position"]
        diff = with_effect.data.yoke_position.to_numpy() - without.data.yoke_position.to_numpy()
        tol = 1e-9 if run["file"].endswith(".tdms") else 2e-3      # CSV: 6 significant digits
        assert np.allclose(diff, expected, atol=tol)
        assert np.array_equal(with_effect.data.rack_roll.to_numpy(), without.data.rack_roll.to_numpy())


def test_all_builtin_effects_add_up_to_the_difference_from_the_plain_plant(tmp_path):
    """Every hidden effect enters through its own contribution(), and nothing else changes."""
    names = tuple(BUILTIN_EFFECTS)
    truth = generate_plant(tmp_path / "all", 8, 3, hidden=names)
    generate_plant(tmp_path / "none", 8, 3)
    effects = {n: for_product(BUILTIN_EFFECTS[n], DEFAULT_PRODUCT) for n in names}
    drift_rates = set()
    for gs, run in rack_drive_runs(truth):
        assert set(run["effects"]) == set(names)
        drift_rates.add(run["effects"]["thermal_drift"]["rate"])
        with_all = read_run(tmp_path / "all" / "inbox" / run["file"])
        plain = read_run(tmp_path / "none" / "inbox" / run["file"])
        ctx = EffectContext(kinematics=kinematics_of(with_all), product=DEFAULT_PRODUCT,
                            rack=RackGeometry.perfect(DEFAULT_PRODUCT))
        expected = {"yoke_position": 0.0, "rack_roll": 0.0}
        for name, effect in effects.items():
            for channel, values in effect.contribution(ctx, run["effects"][name]).items():
                expected[channel] = expected[channel] + values
        yoke = with_all.data.yoke_position.to_numpy() - plain.data.yoke_position.to_numpy()
        roll = with_all.data.rack_roll.to_numpy() - plain.data.rack_roll.to_numpy()
        assert np.allclose(yoke, expected["yoke_position"], atol=2e-3)
        # each file's roll is quantised on its own: the difference is good to one step
        assert np.abs(roll - expected["rack_roll"]).max() <= truth["roll_resolution_deg"] * 1.01
        assert np.array_equal(with_all.data.rack_force.to_numpy(), plain.data.rack_force.to_numpy())
    assert len(drift_rates) == len(rack_drive_runs(truth))      # the transducer drifts anew every run
