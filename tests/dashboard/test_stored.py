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
