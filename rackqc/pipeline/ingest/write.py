"""Put what a reader returned into the SQL store, checking it against what is there.

Each function adds rows on an open connection, inside the caller's transaction,
and raises :class:`ReadError` when the file contradicts the store (an unknown
product, a gear set paired with another rack); the caller commits or rolls
back the whole file at once. SQLAlchemy Core statements, not ORM objects: a
bench file is a handful of rows, and the ORM's unit of work cost more than the
database itself.
"""

from __future__ import annotations

import pandas as pd
from sqlalchemy import Connection, bindparam, insert, select, update

from rackqc.db import models
from rackqc.domain.errors import ReadError
from rackqc.domain.product import Product
from rackqc.domain.records import BenchRun, CmmReport
from rackqc.pipeline.ingest.bench_stats import run_stats, typed_columns

_VALUE_COLUMNS = ("key", "kind", "space", "value", "nominal", "lower_limit", "upper_limit", "unit",
                  "attribute", "source_line")

# Statements built once, values bound at execution: SQLAlchemy compiles each once and caches it.
_PRODUCTS, _RACKS, _GEAR_SETS = models.Product.__table__, models.Rack.__table__, models.GearSet.__table__
_PRODUCT_KNOWN = select(_PRODUCTS.c.id).where(_PRODUCTS.c.id == bindparam("id"))
_PRODUCTS_KNOWN = select(_PRODUCTS.c.id).where(_PRODUCTS.c.id.in_(bindparam("ids", expanding=True)))
_PRODUCT_UPDATE = update(_PRODUCTS).where(_PRODUCTS.c.id == bindparam("product_id"))
_RACK_PRODUCT = select(_RACKS.c.product_id).where(_RACKS.c.serial == bindparam("serial"))
# One query finds the gear set itself and any other gear set already holding its rack or pinion.
_GEAR_SETS_RELATED = select(_GEAR_SETS).where(
    (_GEAR_SETS.c.serial == bindparam("serial")) | (_GEAR_SETS.c.rack_serial == bindparam("rack_serial"))
    | (_GEAR_SETS.c.pinion_serial == bindparam("pinion_serial")))
_REPORT_INSERT = insert(models.CmmReport.__table__).returning(models.CmmReport.__table__.c.id)
_VALUE_INSERT = insert(models.CmmValue.__table__)
_BENCH_INSERT = insert(models.BenchRun.__table__)


def store_product(conn: Connection, product: Product, ingest_id: int) -> None:
    """A new product, or a new revision of a known one (the newest file wins)."""
    design = product.model_dump(mode="json")
    if conn.scalar(_PRODUCT_KNOWN, {"id": product.id}) is None:
        conn.execute(insert(_PRODUCTS), {"id": product.id, "design": design, "ingest_id": ingest_id})
    else:
        conn.execute(_PRODUCT_UPDATE, {"product_id": product.id, "design": design, "ingest_id": ingest_id})


def store_cmm(conn: Connection, report: CmmReport, ingest_id: int, source: str) -> int:
    """Every rack of one CMM file; returns the number of racks."""
    values = report.values
    _require_products(conn, set(values["product"]), source, "the CMM report")
    # Python objects column by column (NaN becomes None, NULL in SQL): rows built from these
    # cost a fifth of DataFrame.to_dict, which was most of the time a CMM file spent here.
    column = {c: values[c].to_numpy(dtype=object, na_value=None)
              for c in (*_VALUE_COLUMNS, "product", "batch", "operator", "machine")}
    racks = values.groupby(["rack_serial", "measured_at"], sort=False).indices
    for (serial, measured_at), rows in racks.items():
        product_id = column["product"][rows[0]]
        _ensure_rack(conn, serial, product_id, source)
        report_id = conn.scalar(_REPORT_INSERT, dict(
            rack_serial=serial, product_id=product_id, measured_at=pd.Timestamp(measured_at).to_pydatetime(),
            batch=_first(column["batch"][rows]), operator=_first(column["operator"][rows]),
            machine=_first(column["machine"][rows]), source_file=source, ingest_id=ingest_id))
        cells = zip(*(column[c][rows].tolist() for c in _VALUE_COLUMNS))
        conn.execute(_VALUE_INSERT, [dict(zip(_VALUE_COLUMNS, row), report_id=report_id) for row in cells])
    return len(racks)


def pair_gear_set(conn: Connection, run: BenchRun) -> None:
    """Record which rack and pinion a gear set holds; a contradiction is a bad file."""
    meta = run.meta
    _require_products(conn, {meta.product}, run.source, "the bench file")
    given = {"rack_serial": meta.rack_serial, "pinion_serial": meta.pinion_serial, "product_id": meta.product}
    related = conn.execute(_GEAR_SETS_RELATED, {"serial": meta.gear_set_serial, **given}).all()
    same = next((row for row in related if row.serial == meta.gear_set_serial), None)
    if same is not None:
        for column, value in given.items():
            if getattr(same, column) != value:
                raise ReadError(run.source, f"header '{column}'",
                                f"gear set {same.serial} was paired with {getattr(same, column)}, this file says {value}",
                                f"the same {column} as the gear set's earlier files")
        return
    for row in related:
        column = "rack_serial" if row.rack_serial == meta.rack_serial else "pinion_serial"
        raise ReadError(run.source, f"header '{column}'", f"{given[column]} is already in gear set {row.serial}",
                        f"a {column.split('_')[0]} not yet built into another gear set")
    conn.execute(insert(_GEAR_SETS), {"serial": meta.gear_set_serial, **given})


def bench_values(run: BenchRun) -> dict:
    """The bench run's row (header and ``run_stats`` summary), but for its samples' path and ingest id.

    Computed where the samples are (an ingest worker), so that only this small dict, not the
    samples, travels to the process that writes the database.
    """
    meta = run.meta
    stats = run_stats(run.columns)
    return dict(gear_set_serial=meta.gear_set_serial, test=meta.test, station=meta.station, operator=meta.operator,
                started_at=meta.start_time, sample_rate_hz=meta.sample_rate_hz, n_samples=run.n_samples,
                duration_s=run.duration_s, stats=stats, source_file=run.source, **typed_columns(stats))


def store_bench(conn: Connection, values: dict, ingest_id: int, series_path: str) -> None:
    """The bench run's row from :func:`bench_values`; its samples are already at ``series_path``."""
    conn.execute(_BENCH_INSERT, dict(values, series_path=series_path, ingest_id=ingest_id))


def _require_products(conn: Connection, product_ids: set[str], source: str, what: str) -> None:
    known = set(conn.scalars(_PRODUCTS_KNOWN, {"ids": sorted(product_ids)}))
    for product_id in sorted(product_ids - known):
        raise ReadError(source, "product", f"{what} is for product {product_id!r}, which has no design file",
                        f"a product whose <product>.toml was ingested (known: {_known(conn)})")


def _known(conn: Connection) -> str:
    ids = list(conn.scalars(select(_PRODUCTS.c.id).order_by(_PRODUCTS.c.id).limit(10)))
    return ", ".join(ids) or "none"


def _ensure_rack(conn: Connection, serial: str, product_id: str, source: str) -> None:
    known = conn.scalar(_RACK_PRODUCT, {"serial": serial})
    if known is None:
        conn.execute(insert(_RACKS), {"serial": serial, "product_id": product_id})
    elif known != product_id:
        raise ReadError(source, f"rack {serial}", f"measured as product {product_id}, known as {known}",
                        "one product per rack serial")


def _first(present) -> str | None:
    return next((str(v) for v in present if v is not None), None)
