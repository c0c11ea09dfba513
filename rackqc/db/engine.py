"""Engines and sessions for the SQL store, configured the same way everywhere.

SQLite is the default single-machine store: WAL lets the dashboard read while
ingestion writes, and foreign keys are off in SQLite unless asked for on every
connection. PostgreSQL is the shared-server option and needs no tuning here. Readers that
must never write (the dashboard, compute workers) open a read-only engine.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from rackqc.config import Settings
from rackqc.db.migrate import upgrade

__all__ = ["make_engine", "read_only_engine", "session_factory", "upgrade"]

BUSY_TIMEOUT_MS = 30_000


def make_engine(url: str | None = None) -> Engine:
    """Engine for ``url``, else ``RACKQC_DB``, else the SQLite file in the data folder."""
    parsed = make_url(url or Settings.load().db_url)
    if parsed.drivername == "postgresql":
        # psycopg 3 is the driver the project installs; plain libpq URLs would pick psycopg2.
        parsed = parsed.set(drivername="postgresql+psycopg")

    if parsed.get_backend_name() != "sqlite":
        return create_engine(parsed, pool_pre_ping=True)

    if parsed.database and parsed.database != ":memory:":
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(parsed)
    event.listen(engine, "connect", _set_sqlite_pragmas)
    return engine


def _set_sqlite_pragmas(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    try:
        # First, so that everything after it waits for other writers instead of failing.
        cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        _switch_to_wal(cursor)
        cursor.execute("PRAGMA foreign_keys=ON")
        # Safe with WAL (a power cut may lose the last commits, never corrupt); FULL fsyncs every commit.
        cursor.execute("PRAGMA synchronous=NORMAL")
    finally:
        cursor.close()


def _switch_to_wal(cursor) -> None:
    # The switch needs the exclusive lock, and while another connection is mid-transaction
    # SQLite refuses it at once, without waiting out busy_timeout (it would deadlock), as
    # when several processes open a new database together. Once switched, the file stays WAL.
    deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1000
    while True:
        try:
            # Answers "wal", or "memory" for an in-memory database, which has no WAL.
            cursor.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def read_only_engine(url: str) -> Engine:
    """An engine that cannot write, and whose every ``connect()`` block reads one snapshot.

    One snapshot, because a page's queries (a table's rows and their count, a gear set's
    report and runs) must agree with each other while the nightly job commits beside them.
    """
    engine = make_engine(url)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _read_only_sqlite)
        # pysqlite begins no transaction before a SELECT, so each statement would read the
        # latest commit; an explicit BEGIN keeps the WAL snapshot of the first read.
        event.listen(engine, "begin", lambda conn: conn.exec_driver_sql("BEGIN"))
    else:
        event.listen(engine, "connect", _read_only_pg)
    return engine


def _read_only_sqlite(dbapi_connection, _record) -> None:
    dbapi_connection.isolation_level = None     # transactions are begun by the "begin" event
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA query_only=ON")
    cursor.close()


def _read_only_pg(dbapi_connection, _record) -> None:
    # psycopg opens a transaction for SET unless autocommit; commit it so it does not linger.
    # Repeatable read: one snapshot per transaction (a read-only one is never refused).
    cursor = dbapi_connection.cursor()
    cursor.execute("SET SESSION CHARACTERISTICS AS TRANSACTION READ ONLY, ISOLATION LEVEL REPEATABLE READ")
    cursor.close()
    dbapi_connection.commit()


def session_factory(engine: Engine) -> sessionmaker[Session]:
    # Objects stay readable after commit: ingestion reports what it stored without a reload.
    return sessionmaker(engine, expire_on_commit=False)
