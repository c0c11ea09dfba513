"""The store as the dashboard sees it: read-only SQL, the Parquet series, the product drawings.

Read-only is enforced by the database, not by discipline
(:func:`rackqc.db.engine.read_only_engine`), so a dashboard bug cannot write a measurement.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterator

from sqlalchemy import Connection, Engine, inspect

from rackqc.config import Settings
from rackqc.db.engine import read_only_engine
from rackqc.db.series import SeriesStore
from rackqc.domain.product import Product
from rackqc.read import queries

REQUIRED_TABLES = ("gear_sets", "bench_runs", "cmm_reports", "cmm_values", "products")


@dataclass
class Store:
    """One per app: opened in ``create_app`` and kept in the Flask config (``rackqc.dashboard.context``)."""

    settings: Settings
    engine: Engine = field(init=False)
    series: SeriesStore = field(init=False)
    _pid: int = field(init=False, default=0)

    def __post_init__(self):
        self.engine = read_only_engine(self.settings.db_url)
        self.series = SeriesStore(self.settings.series_root)
        self._pid = os.getpid()

    @contextmanager
    def connect(self) -> Iterator[Connection]:
        if os.getpid() != self._pid:
            # A background callback runs in a forked process: the parent's pooled connections
            # must not be shared with it (SQLAlchemy "Using Connection Pools with Multiprocessing").
            self.engine.dispose(close=False)
            self._pid = os.getpid()
        with self.engine.connect() as conn:
            yield conn

    def missing_tables(self, tables=REQUIRED_TABLES) -> list[str]:
        """Of ``tables`` (default: those every page needs), the ones the store lacks."""
        with self.connect() as conn:
            present = set(inspect(conn).get_table_names())
        return [t for t in tables if t not in present]

    def products(self) -> dict[str, Product]:
        with self.connect() as conn:
            return {pid: Product.model_validate(design) for pid, design in queries.products(conn).items()}

    def describe(self) -> str:
        """Where the data is, for messages (never the password of a database URL)."""
        return f"{self.engine.url.render_as_string(hide_password=True)} and {self.settings.series_root}"
