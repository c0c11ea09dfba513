"""Every query of the dashboard on SQLite and PostgreSQL, user input only ever a bound parameter."""

from __future__ import annotations

from datetime import date, datetime

import pytest
from conftest import _fresh_pg_database
from sqlalchemy import insert, inspect, text
from sqlalchemy.exc import DBAPIError

from rackqc.config import Settings
from rackqc.db import models as m
from rackqc.db.engine import make_engine, upgrade
from rackqc.read import gearset, queries
from rackqc.read.database import Store

from dashboard_store import N_SETS, ingest_copy

INJECTIONS = ["'; DROP TABLE gear_sets; --", "%", "_", "GS%", "' OR '1'='1", "\" OR 1=1 --", "\\", "GS26-0000%",
              "'); DELETE FROM bench_runs; --", "ＧＳ", "x' UNION SELECT serial, serial FROM gear_sets --"]


@pytest.fixture(scope="module", params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def store(request, plant_inbox, tmp_path_factory) -> Store:
    """One ingested store per backend for the whole module (the queries only read)."""
    data = tmp_path_factory.mktemp(f"queries-{request.param}")
    urls = iter([f"sqlite:///{data / 'rackqc.sqlite'}"]) if request.param == "sqlite" else _fresh_pg_database()
    url = next(urls)
    ingest_copy(plant_inbox, data, url)
    s = Store(Settings.load(data_dir=data, db=url))
    yield s
    s.engine.dispose()
    next(urls, None)  # drops the PostgreSQL database


def test_counts_and_days(store):
    with store.connect() as conn:
        assert queries.counts(conn)["gear_sets"] == N_SETS
        days = queries.test_days(conn)
    assert days and all(isinstance(d, date) for d in days)


@pytest.mark.parametrize("backend", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_test_days_walks_back_over_gaps_and_midnights(backend, tmp_path):
    """The loose index scan lists each day with runs once, latest first, whatever the gaps."""
    urls = iter([f"sqlite:///{tmp_path / 'days.sqlite'}"]) if backend == "sqlite" else _fresh_pg_database()
    engine = make_engine(next(urls))
    upgrade(engine)
    starts = [datetime(2026, 3, 2, 23, 59, 59), datetime(2026, 3, 2, 6), datetime(2026, 3, 1, 0, 0),
              datetime(2026, 2, 20, 12), datetime(2026, 2, 20, 12), datetime(2025, 12, 31, 23, 0)]
    with engine.begin() as conn:
        conn.execute(insert(m.IngestLog).values(id=1, file_name="f", sha256="0" * 64, size_bytes=0, status="ingested",
                                                started_at=starts[0], finished_at=starts[0]))
        conn.execute(insert(m.GearSet).values(serial="GS-1", rack_serial="RK-1", pinion_serial="PN-1", product_id="P"))
        conn.execute(insert(m.BenchRun), [
            {"gear_set_serial": "GS-1", "test": "rack_drive", "station": "EOL-1", "operator": "7", "started_at": t,
             "n_samples": 1, "duration_s": 1.0, "stats": {}, "series_path": "x", "source_file": "f", "ingest_id": 1}
            for t in starts])
    try:
        with engine.connect() as conn:
            assert queries.test_days(conn) == [date(2026, 3, 2), date(2026, 3, 1), date(2026, 2, 20),
                                               date(2025, 12, 31)]
            assert queries.test_days(conn, limit=2) == [date(2026, 3, 2), date(2026, 3, 1)]
    finally:
        engine.dispose()
        next(urls, None)  # drops the PostgreSQL database


@pytest.mark.parametrize("needle", INJECTIONS)
def test_serial_search_binds_injection_strings(store, needle):
    with store.connect() as conn:
        rows, total = queries.gear_set_page(conn, queries.Filters(serial_contains=needle), 0, 100)
        assert total == 0 and rows.empty
        assert queries.gear_set(conn, needle) is None
        assert "gear_sets" in inspect(conn).get_table_names()
        assert queries.counts(conn)["gear_sets"] == N_SETS
    assert not queries.is_serial_text(needle) or needle in ("_",)


def test_serial_search_finds_a_substring_case_insensitively(store):
    with store.connect() as conn:
        rows, total = queries.gear_set_page(conn, queries.Filters(serial_contains="gs26-0000"), 0, 100)
    assert total == N_SETS and len(rows) == N_SETS


def test_page_sorts_by_allowed_columns_only_and_pages(store):
    with store.connect() as conn:
        desc, total = queries.gear_set_page(conn, queries.Filters(), 0, 100, [("yoke_pp_um", "desc")])
        assert total == N_SETS
        assert list(desc["yoke_pp_um"]) == sorted(desc["yoke_pp_um"], reverse=True)
        # An unknown column name is ignored, never interpolated into SQL.
        odd, _ = queries.gear_set_page(conn, queries.Filters(), 0, 100, [("serial; DROP TABLE racks", "asc")])
        assert list(odd["serial"]) == sorted(odd["serial"])
        first, _ = queries.gear_set_page(conn, queries.Filters(), 0, 3)
        second, _ = queries.gear_set_page(conn, queries.Filters(), 3, 6)
        assert len(first) == 3 and not set(first["serial"]) & set(second["serial"])
        huge, _ = queries.gear_set_page(conn, queries.Filters(), 0, 10 ** 9)
        assert len(huge) == N_SETS


def test_filters_by_day_station_and_batch(store):
    with store.connect() as conn:
        day = queries.test_days(conn)[0]
        station = queries.distinct_values(conn, "station")[0]
        _, on_day = queries.gear_set_page(conn, queries.Filters(day_from=day, day_to=day), 0, 100)
        at_station, n_station = queries.gear_set_page(conn, queries.Filters(station=station), 0, 100)
        _, none = queries.gear_set_page(conn, queries.Filters(batch="'; DROP TABLE racks; --"), 0, 100)
    assert on_day >= 1 and n_station >= 1 and set(at_station["station"]) == {station} and none == 0


@pytest.mark.parametrize("by", ["day", "station", "batch"])
def test_trend_aggregates_in_sql(store, by):
    with store.connect() as conn:
        frame = queries.trend(conn, by, {"RP7-M20": (100.0, 0.12)})
    assert frame["n"].sum() == N_SETS
    assert (frame["yoke_pp_max_um"] >= frame["yoke_pp_mean_um"]).all()


def test_capability_moments(store):
    with store.connect() as conn:
        moments = queries.capability(conn)
    assert {"HELIX_L", "HELIX_R", "PRESS_L", "PRESS_R", "PITCH", "OVERBALL"} <= set(moments["kind"])
    assert (moments["mean_square"] >= moments["mean"] ** 2 - 1e-12).all()
    assert (moments["lower"] < 0).all() and (moments["upper"] > 0).all()


def test_latest_runs_reports_and_values(store):
    with store.connect() as conn:
        serials, total = queries.latest_gear_sets(conn, queries.Filters(), 5)
        runs = queries.latest_runs(conn, serials)
        reports, n_racks = queries.latest_reports(conn, queries.Filters(), 100)
        values = queries.cmm_values(conn, reports["id"].tolist())
    assert total == N_SETS and len(serials) == 5 and n_racks == N_SETS
    assert set(runs["gear_set_serial"]) == set(serials)
    assert runs.groupby(["gear_set_serial", "test"]).size().max() == 1
    assert set(values["report_id"]) == set(reports["id"])


def test_gear_set_view_from_the_store(store):
    with store.connect() as conn:
        serial = queries.latest_gear_sets(conn, queries.Filters(), 1)[0][0]
    view = gearset.load_gear_set(store, serial)
    assert set(view.runs) == {"rack_drive", "pinion_drive"}
    assert {f.check for f in view.flags()} == {"yoke_clearance", "rack_force", "pinion_torque", "rack_roll",
                                               "iso1328_grade"}
    assert view.model_error_um() > 0
    with pytest.raises(gearset.NotInStore, match="No gear set 'NOPE'"):
        gearset.load_gear_set(store, "NOPE")
    with pytest.raises(gearset.NotInStore, match="serials are letters"):
        gearset.load_gear_set(store, "'; DROP TABLE gear_sets; --")


def test_the_dashboard_engine_cannot_write(store):
    with store.connect() as conn:
        with pytest.raises(DBAPIError):
            conn.execute(text("DELETE FROM gear_sets"))
    with store.connect() as conn:
        assert queries.counts(conn)["gear_sets"] == N_SETS
