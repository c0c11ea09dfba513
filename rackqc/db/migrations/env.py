"""Alembic environment of the SQL store (see rackqc/db/migrate.py for how it is entered)."""

from __future__ import annotations

from logging.config import fileConfig

from alembic import context
from sqlalchemy import Connection

from rackqc.db.migrate import CONTEXT_OPTIONS, migration_transaction

config = context.config


def run_migrations(connection: Connection) -> None:
    context.configure(connection=connection, **CONTEXT_OPTIONS)
    # Joins the caller's transaction (migration_transaction), which commits or rolls back.
    with context.begin_transaction():
        context.run_migrations()


def run_offline() -> None:
    from rackqc.config import Settings

    context.configure(
        url=config.get_main_option("sqlalchemy.url") or Settings.load().db_url,
        literal_binds=True,
        dialect_opts={"paramstyle": "named"},
        **CONTEXT_OPTIONS,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_from_cli() -> None:
    from rackqc.db.engine import make_engine

    # Only the CLI configures logging: a program calling rackqc.db.engine.upgrade keeps its own.
    if config.config_file_name is not None:
        fileConfig(config.config_file_name)
    engine = make_engine(config.get_main_option("sqlalchemy.url") or None)
    try:
        with engine.connect() as connection, migration_transaction(connection):
            run_migrations(connection)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_offline()
elif config.attributes.get("connection") is not None:
    run_migrations(config.attributes["connection"])
else:
    run_from_cli()
