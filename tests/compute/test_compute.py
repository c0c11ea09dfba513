"""The compute stage on a small generated plant, on SQLite and PostgreSQL.

Predictions are checked against the analytical model run on the raw plant files
(the store is not asked how it got its inputs), and the report each run uses
against truth.json.
"""

from __future__ import annotations

import shutil
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sqlalchemy import delete, select
from typer.testing import CliRunner

from rackqc.cli import app
from rackqc.db import models
from rackqc.db.engine import make_engine, session_factory
from rackqc.physics.analytical import AnalyticalModel
from rackqc.pipeline.compute import EXIT_PREDICTION_ERRORS, versions_for
from rackqc.pipeline.compute.models import REGISTRY, ModelUnavailable
from rackqc.pipeline.stages import run_nightly

from computeplant import (
    PRODUCT_FILE,
    expected_prediction,
    rack_rows,
    remeasurement,
    report_time,
    rms_after_offset,
    run_truth,
    used_report,
)

TESTS = ("rack_drive", "pinion_drive")
#: What each test records, hence what is predicted and summarised.
PREDICTED = {"rack_drive": {"yoke_pp_um", "roll_pp_deg", "rack_force_min_N", "rack_force_max_N",
                            "yoke_rms_um", "roll_rms_deg", "force_rms_N"},
             "pinion_drive": {"pinion_torque_min_Nm", "pinion_torque_max_Nm", "torque_rms_Nm"}}
SUMMARY_COLUMNS = set().union(*PREDICTED.values())
MULTIBODY_SETS = ["GS26-00001", "GS26-00002"]   # the multibody model takes ~1 s a run


def run_stem(truth, serial, test) -> str:
    return Path(run_truth(truth, serial, test)["file"]).stem


def stored_stem(store, serial, test) -> str:
    """The run key the store gave the run (its file name in the series store)."""
    run = store.scalars(select(models.BenchRun).where(models.BenchRun.gear_set_serial == serial,
                                                      models.BenchRun.test == test))[0]
    return Path(run.series_path).stem


def report_id(store, source_name: str, rack: str) -> int:
    reports = store.scalars(select(models.CmmReport).where(models.CmmReport.rack_serial == rack))
    return next(r.id for r in reports if Path(r.source_file).name == source_name)


def check_ok_rows(store, serials, version: str) -> None:
    rows = store.rows()
    for serial in serials:
        for test in TESTS:
            row = rows[(version, stored_stem(store, serial, test))]
            assert row["status"] == "ok" and row["error"] is None
            assert row["gear_set_serial"] == serial
            filled = {c for c in SUMMARY_COLUMNS if row[c] is not None}
            assert filled == PREDICTED[test], (serial, test, version)
            assert row["series_path"].startswith(f"predictions/model={version}/gear_set={serial}/")
            assert store.series.read_run(row["series_path"]).notna().all().all()


def test_every_run_with_a_report_gets_an_ok_analytical_prediction(inbox, store, truth):
    store.ingest(inbox)
    summary = store.compute("analytical")
    assert summary.errors == [] and summary.pending == [] and summary.exit_code == 0
    assert summary.computed == {"analytical": 12} and summary.gear_sets == 6
    assert len(store.rows()) == 12
    check_ok_rows(store, truth["gear_sets"], "analytical")


def test_the_multibody_model_is_a_version_of_its_own(inbox, store):
    left_out = versions_for("all")[1]
    if "multibody" in left_out:
        pytest.skip(left_out["multibody"])
    store.ingest(inbox)
    store.compute("analytical")
    assert store.compute("multibody", serials=MULTIBODY_SETS).computed == {"multibody": 4}
    assert len(store.rows()) == 12 + 4
    check_ok_rows(store, MULTIBODY_SETS, "multibody")


def test_predicted_yoke_is_the_analytical_model_on_the_raw_files(inbox, store, truth, generated_plant):
    store.ingest(inbox)
    store.compute()
    rows = store.rows()
    raw = generated_plant / "inbox"
    for serial, gear_set in truth["gear_sets"].items():
        for test in TESTS:
            report = used_report(truth, serial, test)
            measured_at = datetime.fromisoformat(report["measured_at"])
            cmm = rack_rows(raw / report["file"], gear_set["rack_serial"], measured_at)
            measured, expected = expected_prediction(raw, cmm, run_truth(truth, serial, test)["file"])
            row = rows[("analytical", stored_stem(store, serial, test))]
            stored = store.series.read_run(row["series_path"])
            assert row["cmm_report_id"] == report_id(store, Path(report["file"]).name, gear_set["rack_serial"])
            if test == "rack_drive":
                np.testing.assert_allclose(stored["yoke_position"], expected.yoke_position_um, rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(stored["rack_roll"], expected.rack_roll_deg, rtol=1e-12, atol=1e-15)
                assert row["yoke_pp_um"] == pytest.approx(np.ptp(expected.yoke_position_um), rel=1e-12)
                assert row["rack_force_max_N"] == pytest.approx(np.abs(expected.rack_force_N).max(), rel=1e-12)
                assert row["yoke_rms_um"] == pytest.approx(
                    rms_after_offset(measured["yoke_position"], expected.yoke_position_um), rel=1e-9)
                # Sensor noise of the station is what is left: the model is the generator's own.
                assert row["yoke_rms_um"] < 3 * truth["bench_stations"][run_truth(truth, serial, test)["station"]][
                    "noise"]["yoke_position"] + 1.0
            else:
                np.testing.assert_allclose(stored["pinion_torque"], expected.pinion_torque_Nm, rtol=1e-12)
                assert row["torque_rms_Nm"] == pytest.approx(
                    rms_after_offset(measured["pinion_torque"], expected.pinion_torque_Nm), rel=1e-9)
            np.testing.assert_array_equal(stored["time"], measured["time"])


def test_the_latest_report_before_the_run_is_used(inbox, store, truth, generated_plant, product, tmp_path):
    """An audit after the bench test is not used; one between two runs serves the later run only."""
    serial, rack = "GS26-00003", "RK26-00003"
    store.ingest(inbox)
    store.compute()
    first = store.rows()
    original = generated_plant / "inbox" / used_report(truth, serial, "rack_drive")["file"]
    starts = {t: datetime.fromisoformat(run_truth(truth, serial, t)["start_time"]) for t in TESTS}
    stems = {t: stored_stem(store, serial, t) for t in TESTS}

    def remeasure(name: str, at: datetime, helix_change: float) -> Path:
        remeasurement(generated_plant, truth, product, serial, tmp_path / name / f"{name}.dfq", at,
                      change={"HELIX_L_10": helix_change})
        store.ingest(tmp_path / name)
        return store.data / "archive" / f"{name}.dfq"     # where ingestion keeps it

    remeasure("audit", starts["pinion_drive"] + timedelta(hours=2), 0.05)
    after = store.compute()
    assert after.gear_sets == 0 and not after.computed
    assert store.rows() == first
    assert {first[("analytical", stems[t])]["cmm_report_id"] for t in TESTS} == {
        report_id(store, original.name, rack)}

    between = remeasure("between", starts["rack_drive"] + timedelta(minutes=1), 0.03)
    assert starts["rack_drive"] < starts["rack_drive"] + timedelta(minutes=1) < starts["pinion_drive"]
    assert store.compute().computed == {"analytical": 1}
    rows = store.rows()
    assert rows[("analytical", stems["rack_drive"])] == first[("analytical", stems["rack_drive"])]
    pinion = rows[("analytical", stems["pinion_drive"])]
    assert pinion["cmm_report_id"] == report_id(store, "between.dfq", rack)
    _, expected = expected_prediction(generated_plant / "inbox", rack_rows(between, rack),
                                      run_truth(truth, serial, "pinion_drive")["file"])
    torque = store.series.read_run(pinion["series_path"])["pinion_torque"]
    np.testing.assert_allclose(torque, expected.pinion_torque_Nm, rtol=1e-12)
    _, from_original = expected_prediction(generated_plant / "inbox", rack_rows(original, rack),
                                           run_truth(truth, serial, "pinion_drive")["file"])
    assert np.abs(torque - from_original.pinion_torque_Nm).max() > 1e-4

    before = remeasure("before", starts["rack_drive"] - timedelta(minutes=30), 0.02)
    assert store.compute().computed == {"analytical": 1}      # the pinion drive keeps the later report
    rack_drive = store.rows()[("analytical", stems["rack_drive"])]
    assert rack_drive["cmm_report_id"] == report_id(store, "before.dfq", rack)
    _, expected = expected_prediction(generated_plant / "inbox", rack_rows(before, rack),
                                      run_truth(truth, serial, "rack_drive")["file"])
    np.testing.assert_allclose(store.series.read_run(rack_drive["series_path"])["yoke_position"],
                               expected.yoke_position_um, rtol=1e-12, atol=1e-12)


def test_a_second_compute_computes_nothing(inbox, store):
    store.ingest(inbox)
    store.compute()
    first = store.rows()
    mtimes = file_times(store, first)

    again = store.compute()

    assert again.gear_sets == 0 and not again.computed and again.unchanged == 12
    assert store.rows() == first                               # computed_at included
    assert file_times(store, first) == mtimes


def file_times(store, rows) -> dict[str, int]:
    return {row["series_path"]: (store.series.root / row["series_path"]).stat().st_mtime_ns for row in rows.values()}


def test_a_new_report_recomputes_only_its_gear_set(inbox, store, truth, generated_plant, product, tmp_path):
    serial = "GS26-00005"
    store.ingest(inbox)
    store.compute()
    first = store.rows()
    remeasurement(generated_plant, truth, product, serial, tmp_path / "new" / "remeasured.dfq",
                  report_time(truth, serial) + timedelta(minutes=40), change={"PITCH_08": 4.0})
    store.ingest(tmp_path / "new")

    summary = store.compute()

    assert summary.gear_sets == 1 and summary.computed == {"analytical": 2} and summary.unchanged == 10
    rows = store.rows()
    changed = {key for key in rows if rows[key] != first[key]}
    assert changed == {("analytical", stored_stem(store, serial, t)) for t in TESTS}
    assert all(rows[key]["computed_at"] > first[key]["computed_at"] for key in changed)


def test_a_new_product_revision_recomputes_everything(inbox, store, generated_plant, tmp_path):
    store.ingest(inbox)
    store.compute()
    text = (generated_plant / "inbox" / PRODUCT_FILE).read_text(encoding="utf-8")
    revised = tmp_path / "revision" / "products" / "RP7-M20.toml"
    revised.parent.mkdir(parents=True)
    revised.write_text(text.replace("mesh_mu = 0.08", "mesh_mu = 0.09"), encoding="utf-8")
    assert revised.read_text(encoding="utf-8") != text
    store.ingest(revised.parent.parent)
    assert store.compute().computed == {"analytical": 12}


def test_a_missing_space_the_stroke_needs_is_an_error_row_naming_it(inbox, store, truth, generated_plant, product):
    broken, harmless = "GS26-00003", "GS26-00005"
    for serial, drop in ((broken, ("POS_07", "HELIX_L_07")), (harmless, ("HELIX_R_01",))):
        # The CMM file (of this rack alone) replaced by one that lacks the keys.
        remeasurement(generated_plant, truth, product, serial, inbox / used_report(truth, serial, "rack_drive")["file"],
                      report_time(truth, serial), drop=drop)
    store.ingest(inbox)

    summary = store.compute()

    assert summary.exit_code == EXIT_PREDICTION_ERRORS and len(summary.errors) == 2
    rows = store.rows()
    for test in TESTS:
        row = rows[("analytical", stored_stem(store, broken, test))]
        assert row["status"] == "error" and row["series_path"] is None
        assert row["yoke_pp_um"] is None and row["torque_rms_Nm"] is None
        for part in (broken, stored_stem(store, broken, test), "tooth space 07", "position_mm", "helix_l_deg",
                     "RK26-00003", "CMM4_20261130_a.dfq"):
            assert part in row["error"], (part, row["error"])
    # Space 01 lies beyond the stroke (-75..75 mm): the rack lacking it is predicted.
    others = [row for key, row in rows.items() if row["gear_set_serial"] != broken]
    assert len(others) == 10 and all(row["status"] == "ok" for row in others)

    # Errors are not retried while their inputs stay the same; a complete re-measurement mends them.
    assert store.compute().errors == []
    remeasurement(generated_plant, truth, product, broken, inbox.parent / "fix" / "fixed.dfq",
                  report_time(truth, broken) + timedelta(minutes=30))
    store.ingest(inbox.parent / "fix")
    assert store.compute().computed == {"analytical": 2}
    assert all(row["status"] == "ok" for row in store.rows().values())


def test_an_error_replacing_an_ok_prediction_removes_its_file(inbox, store, truth, generated_plant, product,
                                                              tmp_path):
    serial = "GS26-00003"
    store.ingest(inbox)
    store.compute()
    old = store.rows()[("analytical", stored_stem(store, serial, "rack_drive"))]
    assert (store.series.root / old["series_path"]).exists()
    remeasurement(generated_plant, truth, product, serial, tmp_path / "bad" / "bad.dfq",
                  report_time(truth, serial) + timedelta(minutes=5), drop=("HELIX_R_12",))
    store.ingest(tmp_path / "bad")

    assert len(store.compute().errors) == 2
    error = store.rows()[("analytical", stored_stem(store, serial, "rack_drive"))]["error"]
    assert "tooth space 12 (helix_r_deg)" in error
    assert not (store.series.root / old["series_path"]).exists()


def test_a_run_without_a_report_before_it_is_pending(inbox, store, tmp_path):
    later = tmp_path / "later" / "cmm"
    later.mkdir(parents=True)
    for name in ("RP7-M20_RK26-00002_chr.txt", "RP7-M20_RK26-00002_hdr.txt"):
        shutil.move(str(inbox / "cmm" / name), str(later / name))
    store.ingest(inbox)

    summary = store.compute()

    assert summary.exit_code == 0 and summary.errors == []
    assert len(summary.pending) == 2 and all("GS26-00002" in p and "RK26-00002" in p for p in summary.pending)
    assert {row["gear_set_serial"] for row in store.rows().values()} == {f"GS26-0000{i}" for i in (1, 3, 4, 5, 6)}

    store.ingest(later.parent)
    summary = store.compute()
    assert summary.pending == [] and summary.computed == {"analytical": 2}


def test_an_unknown_product_is_an_error_row_naming_it(inbox, store):
    store.ingest(inbox)
    engine = make_engine(store.db)
    with session_factory(engine).begin() as s:
        s.execute(delete(models.Product))
    engine.dispose()

    summary = store.compute()

    assert len(summary.errors) == 12 and summary.exit_code == EXIT_PREDICTION_ERRORS
    assert all("product 'RP7-M20' is unknown" in e and "gear set GS26-0000" in e for e in summary.errors)


def test_two_workers_give_the_results_of_one(inbox, store):
    store.ingest(inbox)

    assert store.compute(workers=1).computed == {"analytical": 12}
    one_rows, one_frames = store.predictions()
    store.forget_predictions()

    assert store.compute(workers=2).computed == {"analytical": 12}
    two_rows, two_frames = store.predictions()

    assert two_rows == one_rows
    for key, frame in one_frames.items():
        pd.testing.assert_frame_equal(two_frames[key], frame)


def test_the_summary_counts_each_models_cpu_seconds_and_the_line_says_them(inbox, store, monkeypatch):
    """benchmarks/bench_nightly.py splits the compute stage by these: each model's jobs timed where they run."""
    import rackqc.cli.console as console

    store.ingest(inbox)
    summary = store.compute(workers=2)
    assert set(summary.cpu_s) == {"analytical"} and summary.cpu_s["analytical"] > 0
    assert all("cpu_s" not in row for row in store.rows().values())     # a count, never a column
    again = store.compute(workers=1)                                       # nothing due: none spent, none said
    assert again.cpu_s == {}
    lines = []
    monkeypatch.setattr(console, "say", lambda text, *args, **kwargs: lines.append(text))
    console.print_summary(summary)
    console.print_summary(again)
    assert lines[0].endswith(f"; CPU by model, analytical {summary.cpu_s['analytical']:.1f} s")
    assert "CPU by model" not in lines[1]


def test_nightly_computes_the_model_asked_for_after_ingestion(inbox, store, tmp_path):
    # The default is both models (tests/test_demo.py); analytical alone keeps this test fast.
    assert run_nightly(inbox, store.data, store.db, model="analytical") == 0
    assert {version for version, _ in store.rows()} == {"analytical"}
    assert len(store.rows()) == 12
    empty = tmp_path / "empty-inbox"
    empty.mkdir()
    first = store.rows()
    assert run_nightly(empty, store.data, store.db, model="analytical") == 0
    assert store.rows() == first


def test_a_model_that_cannot_be_imported_says_so(monkeypatch, inbox, store):
    monkeypatch.setitem(REGISTRY, "multibody", "rackqc.physics.no_such_model:MultibodyModel")
    specs, left_out = versions_for("all")
    assert [s.name for s in specs] == ["analytical"]
    assert "model 'multibody' is not available" in left_out["multibody"]
    assert "rackqc.physics.no_such_model" in left_out["multibody"]
    with pytest.raises(ModelUnavailable, match="ModuleNotFoundError"):
        versions_for("multibody")

    store.ingest(inbox)
    result = CliRunner().invoke(app, ["compute", "--model", "multibody", "--data", str(store.data), "--db", store.db])
    assert result.exit_code == 1 and "not available" in result.output
    result = CliRunner().invoke(app, ["compute", "--model", "all", "--data", str(store.data), "--db", store.db])
    assert result.exit_code == 0, result.output
    assert {version for version, _ in store.rows()} == {"analytical"}


def test_a_new_model_revision_recomputes_its_version(monkeypatch, inbox, store):
    store.ingest(inbox)
    store.compute()
    assert store.compute().computed == {}
    monkeypatch.setattr(AnalyticalModel, "REVISION", AnalyticalModel.REVISION + 1)
    assert store.compute().computed == {"analytical": 12}


def test_serials_limit_the_batch_and_unknown_ones_are_reported(inbox, store):
    store.ingest(inbox)
    result = CliRunner().invoke(app, ["compute", "--serial", "GS26-00003", "--serial", "GS99-00000",
                                      "--data", str(store.data), "--db", store.db])
    assert result.exit_code == 0, result.output
    assert "GS99-00000" in result.output
    assert {row["gear_set_serial"] for row in store.rows().values()} == {"GS26-00003"}


def test_model_versions_are_recorded_once(inbox, store):
    store.ingest(inbox)
    store.compute()
    store.compute()
    versions = store.scalars(select(models.ModelVersion))
    assert [(v.name, v.model, v.effects, v.params_source) for v in versions] == [
        ("analytical", "analytical", [], "none")]
    assert versions[0].code_version.startswith("0.")

