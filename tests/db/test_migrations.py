"""The migrations build exactly the schema of rackqc.db.models, once, on SQLite and PostgreSQL."""

from __future__ import annotations

import subprocess
import sys
import time

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, inspect, select

from rackqc.db import models
from rackqc.db.engine import make_engine, upgrade
from rackqc.db.migrate import CONTEXT_OPTIONS, alembic_config, migration_transaction

HEAD = ScriptDirectory.from_config(alembic_config()).get_current_head()


def schema_differences(engine: Engine) -> list:
    with engine.connect() as conn:
        return compare_metadata(MigrationContext.configure(conn, opts=CONTEXT_OPTIONS), models.Base.metadata)


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def test_migrations_have_one_head_starting_at_0001():
    script = ScriptDirectory.from_config(alembic_config())
    assert script.get_heads() == [HEAD]
    assert [rev.revision for rev in script.walk_revisions()][-1] == "0001"


def test_upgrade_creates_every_table(engine):
    tables = set(inspect(engine).get_table_names())
    assert tables == set(models.Base.metadata.tables) | {"alembic_version"}
    assert current_revision(engine) == HEAD


def test_migrated_database_matches_the_models(engine):
    # What `alembic check` does: any difference means a model changed without a migration.
    assert schema_differences(engine) == []


def test_upgrade_twice_is_a_no_op(engine, session):
    session.add(models.Rack(serial="RK-1", product_id="P"))
    session.commit()

    upgrade(engine)

    assert current_revision(engine) == HEAD
    assert schema_differences(engine) == []
    assert session.scalars(select(models.Rack.serial)).all() == ["RK-1"]


# Each process sleeps until the same moment, then migrates: the race of a dashboard and an
# ingestion started together on a fresh database. Processes, not threads: Alembic's
# ``context`` and ``op`` are process-wide.
_MIGRATE_AT = """
import sys, time
from rackqc.db.engine import make_engine, upgrade
url, at = sys.argv[1], float(sys.argv[2])
engine = make_engine(url)
time.sleep(max(0.0, at - time.time()))
upgrade(engine)
"""


def test_processes_starting_together_migrate_once(db_url):
    at = time.time() + 3
    procs = [
        subprocess.Popen([sys.executable, "-c", _MIGRATE_AT, db_url, str(at)], stderr=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    failures = []
    for proc in procs:
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        if proc.returncode != 0:
            failures.append(err[-2000:])
    assert failures == []

    engine = make_engine(db_url)
    try:
        assert current_revision(engine) == HEAD
        assert schema_differences(engine) == []
    finally:
        engine.dispose()


def test_downgrade_to_base_and_up_again(engine):
    with engine.connect() as conn, migration_transaction(conn):
        command.downgrade(alembic_config(conn), "base")
    assert set(inspect(engine).get_table_names()) <= {"alembic_version"}

    upgrade(engine)
    assert schema_differences(engine) == []


def test_quality_views_come_and_go_with_their_migration(engine):
    """0003 creates the statistics views with its tables; going back to 0002 drops both, and up again."""
    from importlib import import_module

    quality = import_module("rackqc.db.migrations.versions.0003_quality")
    diagnoses = import_module("rackqc.db.migrations.versions.0004_diagnoses")
    every_view = set(quality.VIEW_ORDER) | set(diagnoses.VIEW_ORDER)
    assert set(inspect(engine).get_view_names()) == every_view
    with engine.connect() as conn:
        for view in every_view:   # every view compiles and runs on an empty store
            assert conn.exec_driver_sql(f"SELECT * FROM {view}").all() == []

    with engine.connect() as conn, migration_transaction(conn):
        command.downgrade(alembic_config(conn), "0002")
    fresh = inspect(engine)
    assert fresh.get_view_names() == []
    assert not {"rack_quality", "gear_set_quality", "quality_flags"} & set(fresh.get_table_names())

    upgrade(engine)
    assert set(inspect(engine).get_view_names()) == every_view
    assert schema_differences(engine) == []


def test_diagnosis_views_come_and_go_with_their_migration(engine):
    """0004 creates the diagnosis tables and prevalence views; back to 0003 drops them, 0003's stay."""
    from importlib import import_module

    quality = import_module("rackqc.db.migrations.versions.0003_quality")
    with engine.connect() as conn, migration_transaction(conn):
        command.downgrade(alembic_config(conn), "0003")
    fresh = inspect(engine)
    assert set(fresh.get_view_names()) == set(quality.VIEW_ORDER)
    assert not {"diagnoses", "diagnosis_effects"} & set(fresh.get_table_names())
    upgrade(engine)
    assert schema_differences(engine) == []


def test_0006_adds_the_pinion_lot_to_stored_gear_sets_and_back(engine):
    """Up from 0005 with gear sets stored: their lot is NULL and the lot view reads it through the
    gear set; back to 0005 the column goes, the gear sets stay and 0004's views come back."""
    from importlib import import_module

    from sqlalchemy import text

    diagnoses = import_module("rackqc.db.migrations.versions.0004_diagnoses")
    with engine.connect() as conn, migration_transaction(conn):
        command.downgrade(alembic_config(conn), "0005")
    assert "pinion_lot" not in {c["name"] for c in inspect(engine).get_columns("gear_sets")}
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO gear_sets (serial, rack_serial, pinion_serial, product_id) "
                          "VALUES ('GS-1', 'RK-1', 'PN-1', 'P')"))

    upgrade(engine)
    assert schema_differences(engine) == []
    with engine.begin() as conn:
        assert conn.execute(text("SELECT serial, pinion_lot FROM gear_sets")).all() == [("GS-1", None)]
        conn.execute(text("UPDATE gear_sets SET pinion_lot = 'PL-7'"))
        definition = {v: conn.exec_driver_sql(f"SELECT * FROM {v}").all() for v in diagnoses.VIEW_ORDER}
    assert all(rows == [] for rows in definition.values())      # every view still compiles and runs
    assert set(inspect(engine).get_view_names()) >= set(diagnoses.VIEW_ORDER)

    with engine.connect() as conn, migration_transaction(conn):
        command.downgrade(alembic_config(conn), "0005")
    assert "pinion_lot" not in {c["name"] for c in inspect(engine).get_columns("gear_sets")}
    assert set(inspect(engine).get_view_names()) >= set(diagnoses.VIEW_ORDER)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT serial FROM gear_sets")).all() == [("GS-1",)]
        assert conn.exec_driver_sql("SELECT * FROM effect_prevalence_by_pinion_lot").all() == []
    upgrade(engine)


def test_0007_adds_the_diagnosis_gains_and_back(engine):
    """Up from 0006 the four gain columns of ``diagnoses`` are there (NULL for rows written before),
    back to 0006 they go and every diagnosis view still runs."""
    from importlib import import_module

    diagnoses = import_module("rackqc.db.migrations.versions.0004_diagnoses")
    gains = {"yoke_gain", "yoke_gain_stderr", "roll_gain", "roll_gain_stderr"}
    assert gains <= {c["name"] for c in inspect(engine).get_columns("diagnoses")}
    with engine.connect() as conn, migration_transaction(conn):
        command.downgrade(alembic_config(conn), "0006")
    assert not gains & {c["name"] for c in inspect(engine).get_columns("diagnoses")}
    with engine.connect() as conn:
        assert all(conn.exec_driver_sql(f"SELECT * FROM {v}").all() == [] for v in diagnoses.VIEW_ORDER)
    upgrade(engine)
    assert schema_differences(engine) == []
