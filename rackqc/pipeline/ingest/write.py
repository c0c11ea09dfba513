"""Put what a reader returned into the SQL store, checking it against what is there.

Each function adds rows on an open connection, inside the caller's transaction,
and raises :class:`ReadError` when the file contradicts the store (an unknown
product, a gear set paired with another rack); the caller commits or rolls
back the whole file at once. Bench files, most of a night, go in batches
(:func:`store_benches`): every file checked first against rows read once for the
batch and a :class:`NightCache`, then the files that pass written with one
statement a table, the ones refused left out whole. SQLAlchemy Core statements,
not ORM objects: a bench file is a handful of rows, and the ORM's unit of work
cost more than the database itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd
from sqlalchemy import Connection, bindparam, insert, select, update

from rackqc.db import models
from rackqc.domain.errors import ReadError
from rackqc.domain.limits import implausible_time
from rackqc.domain.product import Product
from rackqc.domain.records import BenchRun, CmmReport
from rackqc.pipeline.ingest.bench_stats import run_stats, typed_columns

_VALUE_COLUMNS = ("key", "kind", "space", "value", "nominal", "lower_limit", "upper_limit", "unit",
                  "attribute", "source_line")

# Statements built once, values bound at execution: SQLAlchemy compiles each once and caches it.
_PRODUCTS, _RACKS, _GEAR_SETS = models.Product.__table__, models.Rack.__table__, models.GearSet.__table__
_REVISIONS = models.ProductRevision.__table__
_PRODUCT_CURRENT = select(_PRODUCTS.c.design, _PRODUCTS.c.revision).where(_PRODUCTS.c.id == bindparam("id"))
_REPORTS = models.CmmReport.__table__
_SAME_MEASUREMENT = select(_REPORTS.c.id, _REPORTS.c.source_file).where(
    (_REPORTS.c.rack_serial == bindparam("serial")) & (_REPORTS.c.measured_at == bindparam("measured_at")))
_REPORT_VALUES = select(models.CmmValue.__table__.c.key, models.CmmValue.__table__.c.value).where(
    models.CmmValue.__table__.c.report_id == bindparam("report_id"))
_GEAR_SET_PRODUCTS = select(_GEAR_SETS.c.serial, _GEAR_SETS.c.product_id).where(
    _GEAR_SETS.c.rack_serial == bindparam("serial"))
_PRODUCTS_KNOWN = select(_PRODUCTS.c.id).where(_PRODUCTS.c.id.in_(bindparam("ids", expanding=True)))
_PRODUCT_UPDATE = update(_PRODUCTS).where(_PRODUCTS.c.id == bindparam("product_id"))
_RACK_PRODUCT = select(_RACKS.c.product_id).where(_RACKS.c.serial == bindparam("serial"))
# One query finds the gear set itself and any other gear set already holding its rack or pinion.
_GEAR_SETS_RELATED = select(_GEAR_SETS).where(
    (_GEAR_SETS.c.serial == bindparam("serial")) | (_GEAR_SETS.c.rack_serial == bindparam("rack_serial"))
    | (_GEAR_SETS.c.pinion_serial == bindparam("pinion_serial")))
_LOT_UPDATE = update(_GEAR_SETS).where(_GEAR_SETS.c.serial == bindparam("gear_set"))
_REPORT_INSERT = insert(models.CmmReport.__table__).returning(models.CmmReport.__table__.c.id)
_VALUE_INSERT = insert(models.CmmValue.__table__)
_BENCH_INSERT = insert(models.BenchRun.__table__)


def store_product(conn: Connection, product: Product, ingest_id: int) -> list[str]:
    """A new product (revision 1), or a new revision of a known one, its earlier designs kept.

    ``products`` holds the newest design, ``product_revisions`` every design with the file
    that brought it. The same design again (another file's whitespace or comments) is no
    revision. Returns the warnings for the ingest log: what a revision changed.
    """
    design = product.model_dump(mode="json")
    known = conn.execute(_PRODUCT_CURRENT, {"id": product.id}).first()
    if known is not None and known.design == design:
        return []
    revision = 1 if known is None else known.revision + 1
    conn.execute(insert(_REVISIONS), {"product_id": product.id, "revision": revision, "design": design,
                                      "ingest_id": ingest_id})
    values = {"design": design, "ingest_id": ingest_id, "revision": revision}
    if known is None:
        conn.execute(insert(_PRODUCTS), {"id": product.id, **values})
        return []
    conn.execute(_PRODUCT_UPDATE, {"product_id": product.id, **values})
    return [f"product {product.id}: revision {revision} replaces revision {known.revision} "
            f"({design_changes(known.design, design)}); the earlier designs are kept in product_revisions"]


def design_changes(old: dict, new: dict, prefix: str = "") -> str:
    """'pinion.teeth 7 -> 9, ...': the keys whose values differ between two designs."""
    changes = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            inner = design_changes(a, b, f"{prefix}{key}.")
            changes += [inner] if inner else []
        elif a != b:
            changes.append(f"{prefix}{key} {a!r} -> {b!r}")
    return ", ".join(changes)


def store_cmm(conn: Connection, report: CmmReport, ingest_id: int, source: str) -> list[str]:
    """Every rack of one CMM file; returns the warnings for the ingest log.

    A rack measured at the same time as a stored report is the same measurement sent
    again (another line ending, another file name): identical values are a duplicate,
    left out with a warning; other values are a contradiction and refuse the file.
    """
    values = report.values
    warnings = list(report.warnings)
    _require_products(conn, set(values["product"]), source, "the CMM report")
    # Python objects column by column (NaN becomes None, NULL in SQL): rows built from these
    # cost a fifth of DataFrame.to_dict, which was most of the time a CMM file spent here.
    column = {c: values[c].to_numpy(dtype=object, na_value=None)
              for c in (*_VALUE_COLUMNS, "product", "batch", "operator", "machine")}
    racks = values.groupby(["rack_serial", "measured_at"], sort=False).indices
    for (serial, measured_at), rows in racks.items():
        product_id = column["product"][rows[0]]
        when = pd.Timestamp(measured_at).to_pydatetime()
        insane = implausible_time(when)
        if insane:
            raise ReadError(source, f"line {column['source_line'][rows[0]]}, rack {serial}", *insane)
        _ensure_rack(conn, serial, product_id, source)
        duplicate = _duplicate_of(conn, serial, when, column, rows, source)
        if duplicate:
            warnings.append(duplicate)
            continue
        report_id = conn.scalar(_REPORT_INSERT, dict(
            rack_serial=serial, product_id=product_id, measured_at=when,
            batch=_first(column["batch"][rows]), operator=_first(column["operator"][rows]),
            machine=_first(column["machine"][rows]), source_file=source, ingest_id=ingest_id))
        cells = zip(*(column[c][rows].tolist() for c in _VALUE_COLUMNS))
        conn.execute(_VALUE_INSERT, [dict(zip(_VALUE_COLUMNS, row), report_id=report_id) for row in cells])
    return warnings


def _duplicate_of(conn: Connection, serial: str, when, column: dict, rows, source: str) -> str | None:
    """The warning if this rack's measurement at ``when`` is stored already with the same values, else None."""
    stored = conn.execute(_SAME_MEASUREMENT, {"serial": serial, "measured_at": when}).first()
    if stored is None:
        return None
    mine = {(k, _number(v)) for k, v in zip(column["key"][rows].tolist(), column["value"][rows].tolist())}
    theirs = {(k, _number(v)) for k, v in conn.execute(_REPORT_VALUES, {"report_id": stored.id})}
    if mine != theirs:
        raise ReadError(source, f"line {column['source_line'][rows[0]]}, rack {serial}",
                        f"measured at {when} with other values than the stored report from {stored.source_file}",
                        "a re-measurement to carry its own measurement time")
    return (f"{source}: rack {serial} measured at {when} is a duplicate of the report from "
            f"{stored.source_file}; left out")


def _number(value) -> float | None:
    # Rounded: the same text read from two files is the same float, but a database may return it re-rounded.
    return None if value is None else round(float(value), 9)


def pair_gear_set(conn: Connection, run: BenchRun) -> None:
    """Record which rack and pinion a gear set holds; a contradiction is a bad file."""
    meta = run.meta
    _require_products(conn, {meta.product}, run.source, "the bench file")
    measured_as = conn.scalar(_RACK_PRODUCT, {"serial": meta.rack_serial})
    related = [dict(row._mapping) for row in conn.execute(_GEAR_SETS_RELATED, {
        "serial": meta.gear_set_serial, "rack_serial": meta.rack_serial, "pinion_serial": meta.pinion_serial})]
    new, lot = pairing(run, measured_as, related)
    if new is not None:
        conn.execute(insert(_GEAR_SETS), new)
    elif lot is not None:
        conn.execute(_LOT_UPDATE, lot)


def pairing(run: BenchRun, measured_as: str | None, related: list[dict]) -> tuple[dict | None, dict | None]:
    """What a bench file adds to the gear sets: (the new gear set's row, None), (None, its pinion lot's
    update) or (None, None); raises ReadError for a contradiction.

    ``measured_as``: the product the file's rack was measured as (None: not measured yet);
    ``related``: the stored gear sets (rows as dicts) with the file's gear-set, rack or pinion serial.
    """
    meta = run.meta
    if measured_as is not None and measured_as != meta.product:
        raise ReadError(run.source, "header 'product'",
                        f"gear set {meta.gear_set_serial} is product {meta.product}, its rack {meta.rack_serial} "
                        f"was measured as product {measured_as}", "the product of the rack's CMM reports")
    given = {"rack_serial": meta.rack_serial, "pinion_serial": meta.pinion_serial, "product_id": meta.product}
    same = next((row for row in related if row["serial"] == meta.gear_set_serial), None)
    if same is not None:
        for column, value in given.items():
            if same[column] != value:
                raise ReadError(run.source, f"header '{column}'",
                                f"gear set {same['serial']} was paired with {same[column]}, this file says {value}",
                                f"the same {column} as the gear set's earlier files")
        return None, _lot_update(run, same["pinion_lot"])
    for row in related:
        column = "rack_serial" if row["rack_serial"] == meta.rack_serial else "pinion_serial"
        raise ReadError(run.source, f"header '{column}'", f"{given[column]} is already in gear set {row['serial']}",
                        f"a {column.split('_')[0]} not yet built into another gear set")
    return {"serial": meta.gear_set_serial, **given, "pinion_lot": meta.pinion_lot}, None


def _lot_update(run: BenchRun, stored: str | None) -> dict | None:
    """A paired gear set's pinion lot: the first file that names one sets it, a file naming
    another refuses (one pinion has one lot), a file naming none leaves it."""
    lot = run.meta.pinion_lot
    if lot is None or lot == stored:
        return None
    if stored is not None:
        raise ReadError(run.source, "header 'pinion_lot'",
                        f"pinion {run.meta.pinion_serial} of gear set {run.meta.gear_set_serial} is of lot {stored}, "
                        f"this file says {lot}", "the same pinion_lot as the gear set's earlier files, or none")
    return {"gear_set": run.meta.gear_set_serial, "pinion_lot": lot}


#: A bench run's rack travel as a share of its product's toothed rack length: the examples travel
#: 0.86 of it; a tenth is a run in metres labelled mm, more than all of it a rack beyond its teeth.
TRAVEL_SHARE = (0.1, 1.0)


def travel_mm(run: BenchRun) -> float:
    """Peak-to-peak rack position of a run, mm."""
    position = run.columns["rack_position"]
    return float(position.max() - position.min())


def check_travel(conn: Connection, run: BenchRun, travel: float) -> None:
    """Refuse a run whose rack travel no rack of its product can make (:func:`require_travel`)."""
    require_travel(run, Product.model_validate(conn.scalar(select(_PRODUCTS.c.design)
                                                            .where(_PRODUCTS.c.id == run.meta.product))), travel)


def require_travel(run: BenchRun, product: Product, travel: float) -> None:
    """Refuse a run whose rack travel (mm) no rack of ``product`` can make (seed §2: toothed length
    = tooth spaces x transverse pitch p_t = pi m_n / cos(beta))."""
    toothed_mm = product.rack.tooth_spaces * product.transverse_pitch_mm
    lo, hi = (share * toothed_mm for share in TRAVEL_SHARE)
    if not lo <= travel <= hi:
        raise ReadError(run.source, "column 'rack_position'",
                        f"the rack travels {travel:.4g} mm, product {run.meta.product}'s toothed length is "
                        f"{toothed_mm:.4g} mm", f"a travel from {lo:.3g} to {hi:.3g} mm: is the column's unit right?")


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
    for gear_set, built_as in conn.execute(_GEAR_SET_PRODUCTS, {"serial": serial}):
        if built_as != product_id:
            raise ReadError(source, f"rack {serial}", f"measured as product {product_id}, but gear set {gear_set} "
                                                     f"holding it is product {built_as}",
                            "the product of the gear set's bench files")
    if known is None:
        conn.execute(insert(_RACKS), {"serial": serial, "product_id": product_id})
    elif known != product_id:
        raise ReadError(source, f"rack {serial}", f"measured as product {product_id}, known as {known}",
                        "one product per rack serial")


def _first(present) -> str | None:
    return next((str(v) for v in present if v is not None), None)


# --- a batch of bench files, one statement a table (rackqc.pipeline.ingest.run._store_benches) ----

_LOG = models.IngestLog.__table__
#: executemany with RETURNING ("insertmanyvalues" on SQLite and PostgreSQL): the ids in the rows' order.
_LOG_INSERT_MANY = insert(_LOG).returning(_LOG.c.id, sort_by_parameter_order=True)
_PRODUCT_REVISIONS = select(_PRODUCTS.c.id, _PRODUCTS.c.revision).where(
    _PRODUCTS.c.id.in_(bindparam("ids", expanding=True)))
_PRODUCT_DESIGNS = select(_PRODUCTS.c.id, _PRODUCTS.c.revision, _PRODUCTS.c.design).where(
    _PRODUCTS.c.id.in_(bindparam("ids", expanding=True)))
_RACK_PRODUCTS = select(_RACKS.c.serial, _RACKS.c.product_id).where(
    _RACKS.c.serial.in_(bindparam("serials", expanding=True)))
_GEAR_SETS_OF = select(_GEAR_SETS).where(
    _GEAR_SETS.c.serial.in_(bindparam("serials", expanding=True))
    | _GEAR_SETS.c.rack_serial.in_(bindparam("racks", expanding=True))
    | _GEAR_SETS.c.pinion_serial.in_(bindparam("pinions", expanding=True)))


@dataclass
class BenchFile:
    """A bench file ready for the store: its run (header only), its row (:func:`bench_values`), its
    rack travel (mm), where its samples are, and its ingest-log row."""

    run: BenchRun
    values: dict
    travel_mm: float
    series_path: str
    log_row: dict


class NightCache:
    """What does not change within a night, read from the store once, not once a file.

    A product's design is validated once per revision (a product file in the night revises it: one
    query a batch reads the revision numbers); a stored rack keeps its product. Everything else
    (gear sets, the ingest log) is read per batch: another ingester may add to it meanwhile.
    """

    def __init__(self) -> None:
        self._products: dict[str, tuple[int, Product]] = {}
        self._racks: dict[str, str] = {}

    def products(self, conn: Connection, ids: set[str]) -> dict[str, Product]:
        """The stored, current design of each of ``ids`` that has one."""
        revisions = dict(conn.execute(_PRODUCT_REVISIONS, {"ids": sorted(ids)}).all())
        stale = [pid for pid, revision in revisions.items() if self._products.get(pid, (None,))[0] != revision]
        if stale:
            for pid, revision, design in conn.execute(_PRODUCT_DESIGNS, {"ids": stale}):
                self._products[pid] = (revision, Product.model_validate(design))
        return {pid: self._products[pid][1] for pid in revisions}

    def rack_products(self, conn: Connection, serials: set[str]) -> dict[str, str]:
        """Rack serial -> the product it was measured as, for the racks of ``serials`` in the store."""
        unknown = sorted(serials - set(self._racks))
        if unknown:
            self._racks.update(conn.execute(_RACK_PRODUCTS, {"serials": unknown}).all())
        return {serial: self._racks[serial] for serial in serials if serial in self._racks}


def store_benches(conn: Connection, files: list[BenchFile], cache: NightCache) -> dict[int, str]:
    """Check each bench file against the store and the batch's earlier files, then write those that
    pass with one statement a table, in the caller's transaction; returns file index -> the error of
    each file refused, of which nothing is written.

    The same checks as the one-file path (:func:`pair_gear_set`, :func:`check_travel`) on rows read
    once for the batch: a gear set's two runs usually share a batch, the second then pairs with the
    row the first adds.
    """
    metas = [f.run.meta for f in files]
    products = cache.products(conn, {m.product for m in metas})
    racks = cache.rack_products(conn, {m.rack_serial for m in metas})
    stored = {row["serial"]: dict(row) for row in conn.execute(_GEAR_SETS_OF, {
        "serials": sorted({m.gear_set_serial for m in metas}), "racks": sorted({m.rack_serial for m in metas}),
        "pinions": sorted({m.pinion_serial for m in metas})}).mappings()}
    refused, new, lots, accepted = {}, [], [], []
    for k, (f, meta) in enumerate(zip(files, metas)):
        try:
            if meta.product not in products:
                _require_products(conn, {meta.product}, f.run.source, "the bench file")
            related = [row for row in stored.values() if row["serial"] == meta.gear_set_serial
                       or row["rack_serial"] == meta.rack_serial or row["pinion_serial"] == meta.pinion_serial]
            row, lot = pairing(f.run, racks.get(meta.rack_serial), related)
            require_travel(f.run, products[meta.product], f.travel_mm)
        except ReadError as exc:
            refused[k] = str(exc)
            continue
        if row is not None:
            stored[row["serial"]] = dict(row)
            new.append(row)
        if lot is not None:
            stored[lot["gear_set"]]["pinion_lot"] = lot["pinion_lot"]
            lots.append(lot)
        accepted.append(f)
    if accepted:
        ids = conn.execute(_LOG_INSERT_MANY, [f.log_row for f in accepted]).scalars().all()
        if new:
            conn.execute(insert(_GEAR_SETS), new)
        if lots:                          # after the inserts: a lot may name a gear set this batch adds
            conn.execute(_LOT_UPDATE, lots)
        conn.execute(_BENCH_INSERT, [dict(f.values, series_path=f.series_path, ingest_id=log_id)
                                     for f, log_id in zip(accepted, ids)])
    return refused
