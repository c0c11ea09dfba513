"""Every model round-trips, and the database itself enforces the store's rules."""

from __future__ import annotations

from datetime import datetime

import pytest
from sqlalchemy import Engine, delete, event, func, select, text
from sqlalchemy.exc import IntegrityError, OperationalError
from sqlalchemy.orm import Session

from rackqc.db import models
from rackqc.db.engine import make_engine, session_factory, upgrade

T0 = datetime(2026, 11, 30, 9, 7, 0, 123456)
T1 = datetime(2026, 11, 30, 9, 8, 30, 654321)
AWKWARD_FLOAT = 0.1 + 0.2   # needs all 17 digits: a REAL/FLOAT(24) column would round it


def ingest_log(sha: str = "a" * 64, **kw) -> models.IngestLog:
    fields = dict(file_name="RP7-M20.toml", sha256=sha, size_bytes=1234, kind="product", status="ingested",
                  error=None, stored_as="archive/2026-11-30/RP7-M20.toml", started_at=T0, finished_at=T1)
    return models.IngestLog(**(fields | kw))


def gear_set(serial: str = "GS26-00001", rack: str = "RK26-00001", pinion: str = "PN26-00001") -> models.GearSet:
    return models.GearSet(serial=serial, rack_serial=rack, pinion_serial=pinion, product_id="RP7-M20")


def populate(session: Session) -> None:
    log = ingest_log()
    session.add(log)
    session.flush()
    design = {"product": {"id": "RP7-M20"}, "rack": {"normal_module_mm": 2.0, "tooth_spaces": 25},
              "limits": {"rack_force_N": [100.0, 900.0]}, "note": "Zahnstange µm ±"}
    session.add(models.Product(id="RP7-M20", design=design, ingest_id=log.id))
    session.add(models.Rack(serial="RK26-00001", product_id="RP7-M20"))
    # No relationship() links racks to reports, so the ORM would not know to insert the rack first.
    session.flush()
    report = models.CmmReport(rack_serial="RK26-00001", product_id="RP7-M20", measured_at=T0, batch="B7",
                              operator="4711", machine="CMM1", source_file="CMM1_20261130_a.dfq", ingest_id=log.id)
    report.values = [
        models.CmmValue(key="HELIX_L_07", kind="HELIX_L", space=7, value=AWKWARD_FLOAT, nominal=0.0,
                        lower_limit=-0.05, upper_limit=0.05, unit="deg", source_line=42),
        models.CmmValue(key="PITCH_08", kind="PITCH", space=8, value=None, nominal=None, lower_limit=None,
                        upper_limit=None, unit="um", attribute=255, source_line=None),
    ]
    session.add(report)
    session.add(gear_set())
    session.flush()
    session.add(models.BenchRun(
        gear_set_serial="GS26-00001", test="rack_drive", station="EOL-3", operator="4711", started_at=T0,
        sample_rate_hz=100.0, n_samples=3001, duration_s=30.0, yoke_pp_um=AWKWARD_FLOAT, roll_pp_deg=0.0123,
        rack_force_min_N=-812.5, rack_force_max_N=799.25, pinion_torque_min_Nm=None, pinion_torque_max_Nm=None,
        stats={"rack_force": {"0": {"min": -812.5, "max": 799.25, "mean": 1e-300, "pp": 1611.75}}},
        series_path="gear_set=GS26-00001/rack_drive_0123456789ab.parquet",
        source_file="GS26-00001_rack_drive.tdms", ingest_id=log.id))
    session.commit()


def test_every_model_round_trips(engine):
    with session_factory(engine)() as s:
        populate(s)

    with session_factory(engine)() as s:
        log = s.scalars(select(models.IngestLog)).one()
        assert (log.file_name, log.sha256, log.size_bytes, log.kind, log.status, log.error, log.stored_as) == (
            "RP7-M20.toml", "a" * 64, 1234, "product", "ingested", None, "archive/2026-11-30/RP7-M20.toml")
        assert (log.started_at, log.finished_at) == (T0, T1)

        product = s.get(models.Product, "RP7-M20")
        assert product.design["rack"] == {"normal_module_mm": 2.0, "tooth_spaces": 25}
        assert product.design["limits"]["rack_force_N"] == [100.0, 900.0]
        assert product.design["note"] == "Zahnstange µm ±"
        assert product.ingest_id == log.id

        assert s.get(models.Rack, "RK26-00001").product_id == "RP7-M20"

        report = s.scalars(select(models.CmmReport)).one()
        assert (report.rack_serial, report.measured_at, report.batch, report.operator, report.machine) == (
            "RK26-00001", T0, "B7", "4711", "CMM1")
        helix, pitch = sorted(report.values, key=lambda v: v.key)
        assert (helix.key, helix.kind, helix.space, helix.unit, helix.attribute, helix.source_line) == (
            "HELIX_L_07", "HELIX_L", 7, "deg", 0, 42)
        assert (helix.value, helix.nominal, helix.lower_limit, helix.upper_limit) == (AWKWARD_FLOAT, 0.0, -0.05, 0.05)
        assert (pitch.value, pitch.nominal, pitch.attribute, pitch.source_line) == (None, None, 255, None)

        gs = s.get(models.GearSet, "GS26-00001")
        assert (gs.rack_serial, gs.pinion_serial, gs.product_id) == ("RK26-00001", "PN26-00001", "RP7-M20")

        run = s.scalars(select(models.BenchRun)).one()
        assert (run.gear_set_serial, run.test, run.station, run.started_at, run.n_samples) == (
            "GS26-00001", "rack_drive", "EOL-3", T0, 3001)
        assert (run.yoke_pp_um, run.rack_force_min_N, run.rack_force_max_N, run.pinion_torque_min_Nm) == (
            AWKWARD_FLOAT, -812.5, 799.25, None)
        assert run.stats["rack_force"]["0"] == {"min": -812.5, "max": 799.25, "mean": 1e-300, "pp": 1611.75}
        assert run.series_path == "gear_set=GS26-00001/rack_drive_0123456789ab.parquet"


def test_the_same_file_is_logged_once(session):
    session.add(ingest_log(sha="b" * 64))
    session.commit()
    session.add(ingest_log(sha="b" * 64, file_name="copy.toml"))
    with pytest.raises(IntegrityError):
        session.commit()


def test_a_rack_or_pinion_goes_into_one_gear_set_only(session):
    session.add(gear_set())
    session.commit()

    session.add(gear_set(serial="GS26-00002", pinion="PN26-00002"))
    with pytest.raises(IntegrityError):
        session.commit()
    session.rollback()

    session.add(gear_set(serial="GS26-00003", rack="RK26-00003"))
    with pytest.raises(IntegrityError):
        session.commit()


def test_a_rack_is_measured_once_per_time_and_file(session):
    populate(session)
    report = session.scalars(select(models.CmmReport)).one()
    session.add(models.CmmReport(rack_serial=report.rack_serial, product_id="RP7-M20", measured_at=report.measured_at,
                                 source_file="again.dfq", ingest_id=report.ingest_id))
    with pytest.raises(IntegrityError):
        session.commit()


def test_foreign_keys_are_enforced(session):
    # SQLite ignores foreign keys unless every connection turns them on.
    log = ingest_log()
    session.add(log)
    session.flush()
    session.add(models.CmmReport(rack_serial="NO-SUCH-RACK", product_id="P", measured_at=T0,
                                 source_file="x.dfq", ingest_id=log.id))
    with pytest.raises(IntegrityError):
        session.commit()


def test_deleting_a_report_deletes_its_values(session):
    populate(session)
    report = session.scalars(select(models.CmmReport)).one()
    assert len(report.values) == 2

    session.delete(report)   # through the ORM, with the values loaded
    session.commit()
    assert session.scalar(select(func.count()).select_from(models.CmmValue)) == 0


def test_the_database_cascades_report_deletes(session):
    populate(session)
    session.execute(delete(models.CmmReport))   # plain SQL, as a clean-up script would
    session.commit()
    assert session.scalar(select(func.count()).select_from(models.CmmValue)) == 0


# --- SQLite specifics -------------------------------------------------------------------------


@pytest.fixture
def sqlite_engine(tmp_path) -> Engine:
    engine = make_engine(f"sqlite:///{tmp_path / 'rackqc.sqlite'}")
    upgrade(engine)
    yield engine
    engine.dispose()


def test_sqlite_connections_get_the_pragmas(sqlite_engine):
    with sqlite_engine.connect() as conn:
        got = {name: conn.exec_driver_sql(f"PRAGMA {name}").scalar()
               for name in ("journal_mode", "foreign_keys", "busy_timeout", "synchronous")}
    # synchronous reads back as a number: NORMAL is 1.
    assert got == {"journal_mode": "wal", "foreign_keys": 1, "busy_timeout": 30000, "synchronous": 1}


def test_sqlite_file_is_in_wal_mode_for_any_client(sqlite_engine, tmp_path):
    import sqlite3

    # journal_mode=WAL is stored in the file, so even a client without our pragmas uses it.
    with sqlite3.connect(tmp_path / "rackqc.sqlite") as raw:
        assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def _read_during_big_write(writer: Engine, reader: Engine) -> int:
    """Count racks from ``reader`` while ``writer`` has a large write transaction open."""
    with writer.connect() as w:
        # A one-page cache makes the writer spill to the database while still in the
        # transaction, which in a rollback journal needs the exclusive lock.
        w.exec_driver_sql("PRAGMA cache_size=1")
        w.execute(models.Rack.__table__.insert(), [{"serial": f"NEW-{i}", "product_id": "P" * 60}
                                                   for i in range(5000)])
        try:
            with reader.connect() as r:
                return r.scalar(select(func.count()).select_from(models.Rack))
        finally:
            w.rollback()


def _impatient(engine: Engine) -> Engine:
    # A blocked reader fails within 0.2 s instead of waiting out the 30 s busy timeout.
    event.listen(engine, "connect", lambda dbapi, _: dbapi.execute("PRAGMA busy_timeout=200"))
    return engine


def test_a_reader_reads_while_a_writer_holds_a_write_transaction(sqlite_engine, tmp_path):
    with session_factory(sqlite_engine).begin() as s:
        s.add(models.Rack(serial="RK-OLD", product_id="P"))

    reader = _impatient(make_engine(f"sqlite:///{tmp_path / 'rackqc.sqlite'}"))
    try:
        assert _read_during_big_write(sqlite_engine, reader) == 1   # the committed state, not blocked
    finally:
        reader.dispose()


def test_without_wal_that_reader_would_be_blocked(tmp_path):
    # The control experiment: proves the test above can fail.
    engine = make_engine(f"sqlite:///{tmp_path / 'rollback.sqlite'}")
    upgrade(engine)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode=DELETE").scalar() == "delete"
    engine.dispose()

    from sqlalchemy import create_engine

    writer = create_engine(f"sqlite:///{tmp_path / 'rollback.sqlite'}")
    reader = _impatient(create_engine(f"sqlite:///{tmp_path / 'rollback.sqlite'}"))
    try:
        with pytest.raises(OperationalError, match="locked"):
            _read_during_big_write(writer, reader)
    finally:
        writer.dispose()
        reader.dispose()


def test_upgrade_leaves_foreign_keys_on_for_pooled_connections(sqlite_engine):
    # upgrade() turns them off while migrating; the pool must not hand that connection out so.
    upgrade(sqlite_engine)
    with sqlite_engine.connect() as conn:
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
