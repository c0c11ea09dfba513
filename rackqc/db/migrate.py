"""Alembic driven from Python, so the schema migrates from an installed package.

``rackqc/db/alembic.ini`` (for the ``alembic`` CLI, ``alembic -c rackqc/db/alembic.ini ...``)
and ``upgrade()`` share the same environment (``rackqc/db/migrations/env.py``) and the
same guarded transaction, so a migration is all-or-nothing and runs once even
when several processes start against one fresh database.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import Connection, Engine, text

from rackqc.db.models import Base

if TYPE_CHECKING:     # Alembic itself is imported on use: a read-only command never migrates (0.2 s)
    from alembic.config import Config

ALEMBIC_INI = Path(__file__).with_name("alembic.ini")

#: Options of every Alembic migration context, also what the schema tests compare with.
CONTEXT_OPTIONS = {
    "target_metadata": Base.metadata,
    # SQLite cannot ALTER most things: batch mode rebuilds the table instead.
    "render_as_batch": True,
    "compare_type": True,
}

# Any constant works, as long as every rackqc process uses the same one.
_PG_LOCK_KEY = 0x7261636B7163  # b"rackqc"


def alembic_config(connection: Connection | None = None) -> Config:
    """Alembic configuration; with ``connection``, env.py migrates that connection."""
    from alembic.config import Config

    config = Config(str(ALEMBIC_INI))
    config.attributes["connection"] = connection
    return config


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Migrate the database to ``revision``; a no-op when it is there already."""
    from alembic import command

    with engine.connect() as connection, migration_transaction(connection):
        command.upgrade(alembic_config(connection), revision)


@contextmanager
def migration_transaction(connection: Connection) -> Iterator[None]:
    """One transaction that no other migrating process can enter at the same time."""
    if connection.dialect.name == "sqlite":
        with _sqlite_foreign_keys_off(connection), connection.begin():
            # Take the write lock before reading alembic_version: a second process then waits
            # (busy_timeout) and finds the schema migrated, instead of running the same DDL.
            connection.exec_driver_sql("BEGIN IMMEDIATE")
            yield
            violations = connection.exec_driver_sql("PRAGMA foreign_key_check").all()
            if violations:
                raise RuntimeError(f"migration left rows breaking foreign keys: {violations[:10]}")
        return

    with connection.begin():
        if connection.dialect.name == "postgresql":
            # Released at commit or rollback; PostgreSQL DDL is transactional, so waiters see all or nothing.
            connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _PG_LOCK_KEY})
        yield


@contextmanager
def _sqlite_foreign_keys_off(connection: Connection) -> Iterator[None]:
    # A batch migration rebuilds a table by copy, DROP and rename; with foreign keys on, the
    # DROP would cascade-delete the referencing rows (cmm_values of cmm_reports). The pragma
    # is ignored inside a transaction, so it is set before the migration's transaction begins.
    connection.exec_driver_sql("PRAGMA foreign_keys=OFF")
    connection.commit()
    try:
        yield
    finally:
        connection.exec_driver_sql("PRAGMA foreign_keys=ON")
        connection.commit()
