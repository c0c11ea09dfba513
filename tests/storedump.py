"""A whole store as comparable content: every table, the links that matter, and the Parquet files;
and a second empty store beside a test's own, for a run to compare with.

Unlike :func:`plantfiles.store_content`, which names the ingest tables, this reads
every table the schema has (so stages added later, such as quality, are
compared too), without what legitimately differs between two runs of the same
night: surrogate keys (a rolled-back PostgreSQL sequence skips numbers), clock times,
and the folders the runs happened to live in. Input hashes are compared: they name
their inputs by content (rackqc.pipeline.compute.inputs.report_key), so they must not
differ when only the ids do.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

from sqlalchemy import DateTime, MetaData, create_engine, select, text
from sqlalchemy.engine import make_url

from rackqc.db import models

#: Tables of fitted numbers, compared to this many significant digits: a diagnosis's least-squares
#: fits come out an ulp apart in two processes that ran other work before (seen in the kill test),
#: where the models' own predictions are reproducible to the bit.
ROUNDED_TABLES, DIGITS = {"diagnoses", "diagnosis_effects"}, 10
#: Columns that hold when something ran, not what it found.
CLOCK_COLUMNS = {"created_at", "computed_at", "finished_at", "graded_at"}
CLOCK_BY_TABLE = {("ingest_log", "started_at")}


def store_dump(url: str, roots: list[Path]) -> dict:
    """Every row of every table as multisets, the predictions with their run and version, and the Parquet files."""
    engine = create_engine(url)
    meta = MetaData()
    meta.reflect(engine)
    dump: dict = {}
    with engine.connect() as conn:
        for table in meta.sorted_tables:
            if table.name == "alembic_version":
                continue
            kept = [c for c in table.columns if not _surrogate(c) and not _clock(table.name, c)]
            digits = DIGITS if table.name in ROUNDED_TABLES else None
            dump[table.name] = Counter(tuple(_plain(v, roots, digits) for v in row)
                                       for row in conn.execute(select(*kept)))
        P, R, V = models.Prediction, models.BenchRun, models.ModelVersion
        dump["predictions linked"] = Counter(conn.execute(
            select(R.gear_set_serial, R.test, R.started_at, V.name, P.status, P.series_path)
            .join(R, P.bench_run_id == R.id).join(V, P.model_version_id == V.id)).all())
    engine.dispose()
    return dump


def parquet_files(series_root: Path) -> dict[str, str]:
    """Visible Parquet files below the series root (hidden ones are unfinished writes) -> sha256 of their bytes."""
    if not series_root.exists():
        return {}
    return {str(p.relative_to(series_root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(series_root.rglob("*.parquet")) if not any(part.startswith(".") for part in p.parts)}


def _surrogate(column) -> bool:
    return bool(column.foreign_keys) or (column.primary_key and column.name == "id")


def _clock(table: str, column) -> bool:
    return isinstance(column.type, DateTime) and (column.name in CLOCK_COLUMNS or (table, column.name) in CLOCK_BY_TABLE)


def _plain(value, roots: list[Path], digits: int | None = None):
    if digits is not None:
        if isinstance(value, str) and value.startswith(("{", "[")):
            value = json.loads(value)            # a JSON column SQLite hands back as text
        value = _rounded(value, digits)
    if isinstance(value, (dict, list)):
        value = json.dumps(value, sort_keys=True)
    if isinstance(value, str):
        for root in roots:
            value = value.replace(str(root), "<root>")
    return value


def second_database(db_url: str, tmp_path: Path, request) -> str:
    """Another empty store on the same server as ``db_url``."""
    if db_url.startswith("sqlite"):
        return f"sqlite:///{tmp_path / 'crash.sqlite'}"
    url = make_url(db_url)
    name = f"{url.database}_crash"
    admin = create_engine(url.set(database="postgres"), isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}"'))
        conn.execute(text(f'CREATE DATABASE "{name}"'))

    def drop() -> None:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()

    request.addfinalizer(drop)
    return url.set(database=name).render_as_string(hide_password=False)


def _rounded(value, digits: int):
    """Every float in ``value`` (nested in dicts and lists too) to ``digits`` significant digits."""
    if isinstance(value, float):
        return float(f"{value:.{digits}g}")
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v, digits) for v in value]
    return value
