"""Databases for the tests: every test that asks for one runs on SQLite and on PostgreSQL.

PostgreSQL comes from ``RACKQC_TEST_PG_URL`` (``bash scripts/run-tests.sh`` starts
one and sets it); each test gets a database of its own, dropped afterwards. Without
the variable the PostgreSQL cases are skipped on a developer's machine but fail in
CI, where a missing server must never pass as green.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from rackqc.db.engine import make_engine, session_factory, upgrade

PG_URL_VAR = "RACKQC_TEST_PG_URL"

# Tests write their inbox files a moment before ingesting them: no settle time (rackqc.config) for
# the whole session, session fixtures and the commands tests start included; a test of the settle
# time sets its own.
os.environ["RACKQC_SETTLE_S"] = "0"


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'rackqc.sqlite'}"
    else:
        yield from _fresh_pg_database()


def _fresh_pg_database() -> Iterator[str]:
    server = os.environ.get(PG_URL_VAR)
    if not server:
        message = f"{PG_URL_VAR} is not set: start PostgreSQL with `bash scripts/run-tests.sh` (or scripts/start-postgres.sh)"
        if _in_ci():
            pytest.fail(f"CI=true but {message}", pytrace=False)
        pytest.skip(message)

    name = f"rackqc_test_{uuid.uuid4().hex[:16]}"
    admin = make_engine(server)
    # CREATE and DROP DATABASE refuse to run inside a transaction.
    with admin.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield make_url(server).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            # FORCE: a failed test may have left connections open.
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@pytest.fixture
def engine(db_url: str) -> Iterator[Engine]:
    """An engine on a database migrated to head."""
    eng = make_engine(db_url)
    upgrade(eng)
    yield eng
    eng.dispose()


@pytest.fixture
def session(engine: Engine) -> Iterator[Session]:
    with session_factory(engine)() as s:
        yield s
