"""The quality stage as nightly runs it: classes and flags stored on SQLite and PostgreSQL."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from sqlalchemy import text
from sqlalchemy.exc import IntegrityError

from rackqc.config import Settings
from rackqc.db.engine import make_engine
from rackqc.db.series import SeriesStore
from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.quality.deviations import rack_deviations
from rackqc.pipeline.quality.iso1328 import rack_grades
from rackqc.pipeline.quality.judge import NO_RUN
from rackqc.pipeline.quality.run import run_quality
from rackqc.read.database import Store
from rackqc.read.gearset import load_gear_set

from qualityplant import INCOMPLETE, N_SETS, UNASSEMBLED

CHECKS = {"yoke_clearance", "rack_force", "pinion_torque", "rack_roll", "iso1328_grade"}
BENCH_CHECKS = CHECKS - {"iso1328_grade"}


def _rack(store, serial: str) -> str:
    return store.truth["gear_sets"][serial]["rack_serial"]


def _stage(store):
    engine = make_engine(store.db)
    try:
        return run_quality(engine, SeriesStore(store.data / "series"))
    finally:
        engine.dispose()


def test_nightly_stores_a_class_per_report_and_both_sources_per_gear_set(quality_store):
    reports = quality_store.table("cmm_reports")
    classes = quality_store.table("rack_quality")
    assert sorted(classes["cmm_report_id"]) == sorted(reports["id"])

    judged = quality_store.table("gear_set_quality")
    # Seven gear sets reached the bench; the eighth rack is measured, its gear set never assembled.
    assert len(judged) == N_SETS and judged["gear_set_serial"].isna().sum() == 1
    flags = quality_store.table("quality_flags")
    assert len(flags) == N_SETS * len(CHECKS) * 2
    per_rack = flags.groupby(["rack_serial", "source"])["check_name"].apply(set)
    assert all(checks == CHECKS for checks in per_rack)
    statuses = set(flags["status"])
    assert statuses == {"pass", "fail", "unknown"}


def test_stored_classes_are_the_single_rack_grading(quality_store):
    """The stage grades reports in one vectorised pass; each must equal grading its rack alone."""
    design = quality_store.frame("SELECT design FROM products")["design"].iloc[0]
    product = Product.model_validate(design if isinstance(design, dict) else json.loads(design))
    values = quality_store.table("cmm_values")
    stored = quality_store.table("rack_quality").set_index("cmm_report_id")
    for report_id, rows in values.groupby("report_id"):
        rack = RackGeometry.from_cmm(rows, product)
        deviations = rack_deviations(product, rack)
        grades = rack_grades(product, deviations)
        row = stored.loc[report_id]
        expected = float(grades.overall)
        assert (pd.isna(row["overall_class"]) and np.isnan(expected)) or row["overall_class"] == expected
        assert row["single_pitch_um"] == pytest.approx(float(deviations.single_pitch_um), nan_ok=True)
        assert row["helix_slope_l_um"] == pytest.approx(float(deviations.helix_slope_l_um), nan_ok=True)
        assert row["reference_diameter_mm"] == pytest.approx(15.576, abs=1e-3)
    incomplete = quality_store.frame("SELECT cmm_report_id FROM gear_set_quality WHERE rack_serial = :r",
                                     {"r": _rack(quality_store, INCOMPLETE)})["cmm_report_id"].iloc[0]
    assert pd.isna(stored.loc[incomplete, "overall_class"])   # PITCH_05 missing: no class, not a good one


def test_measured_flags_are_the_dashboards_judgement_of_the_same_runs(quality_store):
    """The dashboard judges a gear set from its full runs with its own loader; the stored flags agree."""
    flags = quality_store.frame("SELECT gear_set_serial, check_name, status FROM quality_flags "
                                "WHERE source = 'measured' AND gear_set_serial IS NOT NULL")
    store = Store(Settings.load(data_dir=quality_store.data, db=quality_store.db))
    try:
        for serial, mine in flags.groupby("gear_set_serial"):
            view = load_gear_set(store, serial)
            assert dict(zip(mine["check_name"], mine["status"])) == {f.check: f.status for f in view.flags()}
    finally:
        store.engine.dispose()


def test_unknown_is_never_stored_as_a_pass(quality_store):
    flags = quality_store.table("quality_flags")
    unknown = flags[flags["status"] == "unknown"]
    assert len(unknown) > 0
    assert unknown[["value", "value_lo", "value_hi"]].isna().all().all()
    assert (unknown["reason"].str.len() > 0).all()
    assert (flags.loc[flags["status"] == "pass", "reason"] == "").all()

    rack = _rack(quality_store, INCOMPLETE)
    iso = flags[(flags["rack_serial"] == rack) & (flags["check_name"] == "iso1328_grade")]
    assert set(iso["status"]) == {"unknown"}
    summary = quality_store.frame("SELECT measured_verdict, predicted_verdict FROM gear_set_summary "
                                  "WHERE rack_serial = :r", {"r": rack})
    assert "pass" not in set(summary.iloc[0])

    engine = make_engine(quality_store.db)
    try:
        with pytest.raises(IntegrityError), engine.begin() as conn:
            conn.execute(text("UPDATE quality_flags SET status = 'ok' WHERE rack_serial = :r"), {"r": rack})
    finally:
        engine.dispose()


def test_a_rack_not_yet_on_the_bench_has_predicted_flags(quality_store):
    rack = _rack(quality_store, UNASSEMBLED)
    flags = quality_store.frame("SELECT f.*, mv.name AS version FROM quality_flags f "
                                "LEFT JOIN model_versions mv ON mv.id = f.model_version_id "
                                "WHERE f.rack_serial = :r", {"r": rack})
    assert flags["gear_set_serial"].isna().all()
    predicted = flags[flags["source"] == "predicted"]
    assert set(predicted["check_name"]) == CHECKS
    assert set(predicted["status"]) <= {"pass", "fail"} and set(predicted["version"]) == {"analytical"}
    assert predicted["cmm_report_id"].notna().all()
    measured = flags[(flags["source"] == "measured") & flags["check_name"].isin(BENCH_CHECKS)]
    assert set(measured["status"]) == {"unknown"} and set(measured["reason"]) == {NO_RUN}
    assert measured["bench_run_id"].isna().all()


def test_rerun_changes_nothing_and_recomputing_gives_identical_rows(quality_store):
    def snapshot():
        tables = {name: quality_store.table(name) for name in ("rack_quality", "gear_set_quality", "quality_flags")}
        tables["quality_flags"] = tables["quality_flags"].drop(columns=["id"])
        return {name: frame.sort_values(list(frame.columns[:3])).reset_index(drop=True).astype(str)
                for name, frame in tables.items()}

    before = snapshot()
    again = _stage(quality_store)
    assert (again.reports, again.gear_sets, again.unchanged) == (0, 0, N_SETS)

    engine = make_engine(quality_store.db)
    try:
        with engine.begin() as conn:   # as if the rules had changed: everything is due again
            conn.execute(text("UPDATE gear_set_quality SET input_hash = 'stale'"))
            conn.execute(text("UPDATE rack_quality SET input_hash = 'stale'"))
    finally:
        engine.dispose()
    redone = _stage(quality_store)
    assert (redone.reports, redone.gear_sets) == (len(before["rack_quality"]), N_SETS)
    after = snapshot()
    for name in before:
        pd.testing.assert_frame_equal(after[name], before[name])


def test_dashboard_reads_the_stored_flags_and_classes(quality_store):
    """The overview's night and the statistics page count what the quality stage stored."""
    from rackqc.read import queries

    flags = quality_store.table("quality_flags")
    judged = quality_store.table("gear_set_quality")
    tested = judged[judged["tested_on"].notna()]
    day = pd.Timestamp(str(tested["tested_on"].iloc[0])).date()
    engine = make_engine(quality_store.db)
    try:
        with engine.connect() as conn:
            night = queries.quality_summary(conn, queries.Filters(day_from=day, day_to=day))
            counts = queries.stored_flag_counts(conn, queries.Filters(day_from=day))
            classes = queries.stored_classes(conn, queries.Filters())
    finally:
        engine.dispose()
    on_day = tested[[str(d) == str(day) for d in tested["tested_on"]]]
    assert sorted(night["serial"]) == sorted(on_day["gear_set_serial"])
    measured = flags[(flags["source"] == "measured") & flags["rack_serial"].isin(on_day["rack_serial"])]
    for row in night.itertuples(index=False):
        mine = measured[measured["gear_set_serial"] == row.serial]
        assert {c: getattr(row, c) for c in CHECKS} == dict(zip(mine["check_name"], mine["status"]))
    expected = measured.groupby(["check_name", "status"]).size()
    assert dict(zip(zip(counts["check_name"], counts["status"]), counts["n"].astype(int))) == expected.to_dict()
    assert len(classes) == len(tested) and classes.isna().sum() == 1   # the rack whose report lacks PITCH_05


def test_dashboard_quality_queries_are_empty_on_a_store_before_0003(tmp_path):
    """The dashboard never migrates: on a store last migrated to 0002 the pages show nothing stored."""
    from rackqc.db.engine import upgrade
    from rackqc.read import queries

    engine = make_engine(f"sqlite:///{tmp_path / 'old.sqlite'}")
    try:
        upgrade(engine, "0002")
        with engine.connect() as conn:
            assert queries.quality_summary(conn, queries.Filters()).empty
            assert queries.stored_classes(conn, queries.Filters()).empty
            assert queries.stored_flag_counts(conn, queries.Filters()).empty
    finally:
        engine.dispose()
