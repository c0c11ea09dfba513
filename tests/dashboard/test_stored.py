"""The read side shows what the night's stages stored, and says so where it had to compute.

A nightly-run store (predictions, ISO classes and flags stored) on SQLite and PostgreSQL, and an
ingest-only store (nothing computed yet) for the labelled fallback.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import _fresh_pg_database
from sqlalchemy import text

from rackqc.config import Settings
from rackqc.read import gearset, queries
from rackqc.read.database import Store

from dashboard_store import N_SETS, ingest_copy


@pytest.fixture(scope="module", params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def night(request, plant_inbox, tmp_path_factory) -> Store:
    """A store after the nightly job, per backend."""
    data = tmp_path_factory.mktemp(f"night-{request.param}")
    urls = iter([f"sqlite:///{data / 'rackqc.sqlite'}"]) if request.param == "sqlite" else _fresh_pg_database()
    url = next(urls)
    ingest_copy(plant_inbox, data, url, nightly=True)
    s = Store(Settings.load(data_dir=data, db=url))
    yield s
    s.engine.dispose()
    next(urls, None)


@pytest.fixture(scope="module")
def ingested(plant_inbox, tmp_path_factory) -> Store:
    """A store the compute and quality stages have not run on."""
    data = tmp_path_factory.mktemp("ingested")
    ingest_copy(plant_inbox, data)
    s = Store(Settings.load(data_dir=data))
    yield s
    s.engine.dispose()


def _stored(store: Store, sql: str, **params):
    with store.connect() as conn:
        return conn.execute(text(sql), params).all()


def test_verdict_page_puts_failures_first_with_their_checks(night):
    with night.connect() as conn:
        rows, total = queries.verdict_page(conn, queries.Filters(), 0, 100)
    assert total == N_SETS and len(rows) == N_SETS
    failing = {s for (s,) in _stored(night, "SELECT DISTINCT gear_set_serial FROM quality_flags "
                                            "WHERE source = 'measured' AND status = 'fail'")}
    assert failing, "the generated plant has a failing gear set (its rack is ISO class 9 against 8)"
    # Failures first, each with its failing checks; then the rest, none with a failing check.
    assert set(rows["serial"][:len(failing)]) == failing
    assert list(rows["verdict"][:len(failing)]) == ["fail"] * len(failing)
    assert all(f["status"] == "fail" for fs in rows["failing"][:len(failing)] for f in fs)
    assert all(not any(f["status"] == "fail" for f in fs) for fs in rows["failing"][len(failing):])
    classes = dict(_stored(night, "SELECT g.gear_set_serial, q.overall_class FROM gear_set_quality g "
                                  "JOIN rack_quality q ON q.cmm_report_id = g.cmm_report_id"))
    assert {s: c for s, c in zip(rows["serial"], rows["iso_class"])} == classes
    # A sort the user asks for replaces failures-first; the search narrows the page.
    with night.connect() as conn:
        by_serial, _ = queries.verdict_page(conn, queries.Filters(), 0, 100, [("serial", "asc")])
        one, n = queries.verdict_page(conn, queries.Filters(serial_contains=rows["serial"][3]), 0, 100)
    assert list(by_serial["serial"]) == sorted(rows["serial"])
    assert n == 1 and list(one["serial"]) == [rows["serial"][3]]


def test_verdict_pages_tile_the_table_across_the_buckets(night):
    """Windows of any size (the grid's blocks) put together give the one failures-first table."""
    with night.connect() as conn:
        whole, total = queries.verdict_page(conn, queries.Filters(), 0, 100)
        for size in (1, 3):
            tiles = [queries.verdict_page(conn, queries.Filters(), lo, lo + size) for lo in range(0, total, size)]
            assert [s for rows, _ in tiles for s in rows["serial"]] == list(whole["serial"])
            assert {n for _, n in tiles} == {total}


def test_gear_set_view_reads_the_stored_prediction_class_and_flags(night):
    with night.connect() as conn:
        serial = queries.verdict_page(conn, queries.Filters(), 0, 1)[0]["serial"][0]
    view = gearset.load_gear_set(night, serial)
    assert view.computed() == []
    run = view.runs["rack_drive"]
    (path,) = _stored(night, "SELECT p.series_path FROM predictions p JOIN model_versions v "
                             "ON v.id = p.model_version_id WHERE p.bench_run_id = :run AND v.name = 'analytical'",
                      run=run.run_id)[0]
    stored = night.series.read_run(path)["yoke_position"].to_numpy(float)
    shown = run.predictions[gearset.ANALYTICAL]["yoke_position"]
    # The stored samples, shifted by the one constant that meets the measurement (arbitrary zero).
    offset = np.nanmean(shown - stored)
    assert np.allclose(shown, stored + offset, equal_nan=True)
    (overall,) = _stored(night, "SELECT q.overall_class FROM gear_set_quality g JOIN rack_quality q "
                                "ON q.cmm_report_id = g.cmm_report_id WHERE g.gear_set_serial = :s", s=serial)[0]
    assert view.iso_class == overall
    flags = dict(_stored(night, "SELECT check_name, status FROM quality_flags WHERE gear_set_serial = :s "
                                "AND source = 'measured'", s=serial))
    assert {f.check: f.status for f in view.judged()} == flags
    assert view.verdict() == "fail"


def test_stored_flags_win_over_a_judgement_made_here(night, tmp_path):
    """The page shows the stage's verdict even where judging again would say otherwise (a model
    revision, a changed rule): a stored pass the data would fail stays the stored pass."""
    with night.connect() as conn:
        serial = queries.verdict_page(conn, queries.Filters(), 0, 1)[0]["serial"][0]
    view = gearset.load_gear_set(night, serial)
    stored = view.stored_flags.assign(status="pass", reason="")
    relabelled = gearset.GearSetView(view.info, view.product, view.report, view.cmm, view.rack, view.runs,
                                     view.stored_iso_class, stored)
    assert relabelled.verdict() == "pass"
    assert any(f.status == "fail" for f in relabelled.flags())   # judged here, it would fail


def test_an_unjudged_gear_set_is_computed_here_and_says_so(ingested):
    with ingested.connect() as conn:
        serial = queries.latest_gear_sets(conn, queries.Filters(), 1)[0][0]
    view = gearset.load_gear_set(ingested, serial)
    computed = view.computed()
    assert "the analytical prediction of the rack drive run" in computed
    assert "the ISO 1328-1 class" in computed and "the quality flags" in computed
    assert not math.isnan(view.iso_class)
    assert {f.check for f in view.judged()} == {"yoke_clearance", "rack_force", "pinion_torque", "rack_roll",
                                                "iso1328_grade"}
    with ingested.connect() as conn:
        rows, _ = queries.verdict_page(conn, queries.Filters(), 0, 100)
    assert set(rows["verdict"]) == {queries.NOT_JUDGED}


# --- the night's stored diagnoses, read by the Overview and the Diagnose page (issues 15.3, 17.4) ----

def _reports(store: Store) -> dict[str, dict]:
    import json

    rows = _stored(store, "SELECT d.gear_set_serial, d.report FROM diagnoses d JOIN model_versions v "
                          "ON v.id = d.model_version_id WHERE v.name = 'analytical' AND d.status = 'ok'")
    return {s: (json.loads(r) if isinstance(r, str) else r) for s, r in rows}


def test_the_stored_population_is_what_diagnosing_the_stored_reports_gives(night):
    from rackqc.pipeline.diagnose import diagnose_population
    from rackqc.read.diagnosis import stored_population

    reports = _reports(night)
    assert len(reports) == N_SETS, "the nightly job diagnosed every gear set"
    with night.connect() as conn:
        got = {g["group"]: g for g in stored_population(conn, queries.Filters(), "station")}
    want = {g["group"]: g for g in diagnose_population(reports.values(), by="station").groups}
    assert set(got) == set(want) and len(got) > 1
    for station, g in want.items():
        assert got[station]["n_sets"] == g["n_sets"]
        assert [(e["effect"], e["missing_count"]) for e in got[station]["effects"]] == \
            [(e["effect"], e["missing_count"]) for e in g["effects"]]
        # The sizes behind the physics warnings, from diagnosis_effects' params alone.
        for mine, theirs in zip(got[station]["effects"], g["effects"]):
            assert mine["params"]["size"]["mean"] == pytest.approx(theirs["params"]["size"]["mean"], rel=1e-12)
        assert got[station]["unexplained"] == g["unexplained"]
    # The population's gain test from the diagnoses' gain columns alone: every gear set in one group,
    # and every test's numbers shown (GAIN_P 1: a warning whatever the p-values).
    from rackqc.pipeline.diagnose import population

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(population, "GAIN_P", 1.0)
        with night.connect() as conn:
            [stored] = stored_population(conn, queries.Filters(), None)
        [recomputed] = diagnose_population(reports.values()).groups
    # (the yoke's runout, concluded on most of this plant's gear sets, leaves too few for a yoke test)
    assert [w["channel"] for w in stored["warnings"]] == [w["channel"] for w in recomputed["warnings"]]
    assert "roll" in [w["channel"] for w in stored["warnings"]]
    for mine, theirs in zip(stored["warnings"], recomputed["warnings"]):
        for key in ("n_sets", "gain_mean", "gain_mean_stderr", "gain_rms_excess", "rms_z", "p_scatter", "p_mean"):
            assert mine[key] == pytest.approx(theirs[key], rel=1e-12), key
    gains = {serial: (g, se) for serial, g, se in _stored(
        night, "SELECT d.gear_set_serial, d.roll_gain, d.roll_gain_stderr FROM diagnoses d JOIN model_versions v "
               "ON v.id = d.model_version_id WHERE v.name = 'analytical' AND d.status = 'ok'")}
    for serial, report in reports.items():
        assert gains[serial] == (report["gains"]["roll"]["g"], report["gains"]["roll"]["stderr"])
    assert len(gains) == len(reports) and all(se > 0 for _, se in gains.values())


def test_missing_effects_per_serial_are_the_stored_reports(night):
    reports = _reports(night)
    with night.connect() as conn:
        got = queries.missing_effects(conn, [*reports, "GS-NOT-THERE"])
    assert got == {s: sorted(r["missing"]) for s, r in reports.items()}
    assert "pinion_runout" in got[min(got)]


def test_a_stored_diagnosis_is_read_while_its_inputs_are_current(night):
    import dataclasses

    from rackqc.pipeline.diagnose.key import RULES_VERSION
    from rackqc.read.diagnosis import report_for, stored_report

    serial = min(_reports(night))
    view = gearset.load_gear_set(night, serial)
    stored = stored_report(night, view)
    assert stored.current and stored.stale == "" and stored.rules_version == RULES_VERSION
    assert "model version analytical" in stored.provenance() and RULES_VERSION in stored.provenance()
    report, source = report_for(night, view)
    assert source == stored and report == stored.report
    # Another CMM uncertainty is another input: the stored row is no longer today's, and is not used.
    other = Store(dataclasses.replace(night.settings, cmm_uncertainty_table={"HELIX": 0.05}))
    try:
        stale = stored_report(other, view)
        assert not stale.current and "inputs have changed" in stale.stale
    finally:
        other.engine.dispose()


def test_the_store_stamp_changes_when_a_stage_writes(plant_inbox, tmp_path):
    """Aggregates over the whole store are cached per stamp (rackqc.dashboard.context.per_store_state):
    a stamp that missed a stage's write would show yesterday's totals and trends."""
    from rackqc.pipeline.stages import run_compute, run_quality

    data = ingest_copy(plant_inbox, tmp_path)
    s = Store(Settings.load(data_dir=data))
    try:
        stamps = []
        for stage in (lambda: None, lambda: run_compute(data, None), lambda: run_quality(data, None)):
            stage()
            with s.connect() as conn:
                stamps.append(queries.store_stamp(conn))
        ingested, computed, judged = stamps
        assert ingested[:2] != (None, None) and ingested[2:] == (None, None, None)
        assert computed[2] is not None and computed != ingested
        assert judged[3] is not None and judged != computed
        with s.connect() as conn:
            assert queries.store_stamp(conn) == judged   # nothing written, the same stamp
    finally:
        s.engine.dispose()


def test_the_population_gain_warning_reads_in_plant_words():
    """The Diagnose page's line for a group whose runs together show a gain (population.gain_warnings)."""
    from rackqc.pipeline.diagnose import diagnose_population
    from rackqc.read.diagnosis import warning_words

    reports = [{"gear_set": f"S{i}", "missing": [], "unexplained": [], "meta": {"station": "EOL-2"},
                "candidates": [], "gains": {"roll": {"g": g, "stderr": 0.027}}}
               for i, g in enumerate([0.08, -0.07, 0.09, -0.06, 0.07])]
    [group] = diagnose_population(reports, by="station").groups
    head, rest = warning_words(group["warnings"][0], group, "station")
    assert head == "The roll of station EOL-2 follows the prediction with gains beyond what each run's CMM allows"
    assert "over 5 gear sets whose runs alone show nothing there" in rest and "too small to see in one run" in rest
