"""The quality stage: ISO 1328-1 classes of every CMM report and flags of every gear set, stored.

Incremental and idempotent like the compute stage: every report and gear set
has an input hash (its report, its latest runs, its product's design, the
rules' version; reports and runs named by their files' content, as compute
names them, never by the store's ids); what is stored with the same hash is
left alone, so a rerun writes nothing and leaves identical rows. What changed
is replaced in one transaction per chunk of gear sets, so a crash leaves each
gear set either judged or still due.

Per gear set, and per rack measured but not assembled yet (its gear set to be;
docs/quality.md, "Stored classes and flags"):

- its CMM report is the latest of its rack measured before its latest bench
  run (rack drive, else pinion drive), as the compute stage chooses; without a
  bench run, or with none measured before it, the rack's latest report;
- measured flags from the latest run of each test, read from the series store;
  with no bench run yet, every bench check is unknown;
- predicted flags from that CMM report alone (:mod:`rackqc.pipeline.quality.judge`),
  so a gear set has them before it reaches the bench.
"""

from __future__ import annotations

import hashlib
import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Iterator, Sequence

import pandas as pd
from sqlalchemy import Connection, Engine, delete, insert, select

from rackqc.db import models as m
from rackqc.db.engine import session_factory
from rackqc.db.series import SeriesStore
from rackqc.domain.product import Product, StoredDesignInvalid, stored_product
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.compute.inputs import report_key
from rackqc.pipeline.compute.versions import baseline, ensure_versions
from rackqc.pipeline.quality.flags import CHECK_CHANNEL, Flag, functional_flags
from rackqc.pipeline.quality.judge import flag_row, measured_flags, predicted_flags, rack_quality_rows

#: Part of every input hash: a change of the rules or their code makes everything due again.
RULES_VERSION = "quality-1"
#: The model of the predicted flags (the nightly baseline, milliseconds a rack).
PREDICTING_MODEL = "analytical"
#: Gear sets judged and written per transaction; bounds the memory of the predicted channels.
CHUNK = 200
#: Ids per IN (...) list: far below SQLite's and PostgreSQL's limits on bound parameters.
IN_CHUNK = 500
READ_THREADS = 4
#: What the flags read of a run.
RUN_COLUMNS = ("rack_position", "direction", *CHECK_CHANNEL.values())
NO_REPORT = "no CMM report of the gear set's rack in the store yet"


@dataclass
class QualitySummary:
    reports: int = 0                      # CMM reports graded by this run
    gear_sets: int = 0                    # gear sets judged by this run
    unchanged: int = 0                    # gear sets whose stored flags still hold
    pending: list[str] = field(default_factory=list)   # waiting for a product file


def run_quality(engine: Engine, series: SeriesStore, serials: Sequence[str] | None = None,
                on_plan: Callable[[int], None] | None = None,
                on_chunk: Callable[[int], None] | None = None) -> QualitySummary:
    """Grade every CMM report and judge every gear set (of ``serials``, or all) whose inputs changed."""
    summary = QualitySummary()
    with engine.connect() as conn:
        inputs = _read_inputs(conn, serials)
    products, bad = _products(inputs["designs"])
    reports = inputs["reports"]
    reports["input_hash"] = [_hash(report_key(sha, rack, at), inputs["designs"].get(p)) for sha, rack, at, p in
                             zip(reports["sha256"], reports["rack_serial"], reports["measured_at"], reports["product_id"])]
    plan = plan_gear_sets(inputs["gear_sets"], inputs["runs"], reports)

    waiting = ~plan["product_id"].isin(list(products))
    summary.pending += [f"rack {r}: {bad.get(p) or f'product {p!r} has no design file in the store'}"
                        for r, p in zip(plan.loc[waiting, "rack_serial"], plan.loc[waiting, "product_id"])]
    plan = plan[~waiting]
    if serials:
        plan = plan[plan["serial"].isin(list(serials))]
    due_reports = reports[reports["product_id"].isin(list(products))
                          & (reports["input_hash"] != reports["id"].map(inputs["graded"]))]
    due = plan[plan["input_hash"] != plan["rack_serial"].map(inputs["judged"])]
    summary.unchanged = len(plan) - len(due)
    if on_plan:
        on_plan(len(due))

    sessions = session_factory(engine)
    with sessions.begin() as session:
        version_id = ensure_versions(session, [baseline(PREDICTING_MODEL)])[PREDICTING_MODEL].id
    for chunk in _chunks(due_reports, CHUNK):
        with engine.connect() as conn:
            racks = _racks(conn, chunk["id"].tolist(), dict(zip(chunk["id"], chunk["product_id"])), products)
        rows = [row for pid, mine in chunk.groupby("product_id")
                for row in rack_quality_rows(products[pid], {int(i): racks[i] for i in mine["id"]})]
        hashes = dict(zip(chunk["id"], chunk["input_hash"]))
        _replace(sessions, m.RackQuality, m.RackQuality.cmm_report_id, chunk["id"].tolist(),
                 [row | {"input_hash": hashes[row["cmm_report_id"]]} for row in rows])
        summary.reports += len(rows)
    for chunk in _chunks(due, CHUNK):
        _judge_chunk(engine, sessions, series, chunk, products, version_id)
        summary.gear_sets += len(chunk)
        if on_chunk:
            on_chunk(len(chunk))
    return summary


def _read_inputs(conn: Connection, serials: Sequence[str] | None) -> dict:
    CR, GS, BR, IL = m.CmmReport, m.GearSet, m.BenchRun, m.IngestLog
    gear_sets = select(GS.serial, GS.rack_serial, GS.product_id)
    runs = (select(BR.id, BR.gear_set_serial, BR.test, BR.station, BR.started_at, BR.series_path, IL.sha256)
            .join(IL, IL.id == BR.ingest_id))
    if serials:
        gear_sets = gear_sets.where(GS.serial.in_(list(serials)))
        runs = runs.where(BR.gear_set_serial.in_(list(serials)))
    return {
        "designs": dict(conn.execute(select(m.Product.id, m.Product.design)).all()),
        "reports": _frame(conn, select(CR.id, CR.rack_serial, CR.product_id, CR.measured_at, IL.sha256)
                          .join(IL, IL.id == CR.ingest_id)),
        "gear_sets": _frame(conn, gear_sets),
        "runs": _frame(conn, runs),
        "graded": dict(conn.execute(select(m.RackQuality.cmm_report_id, m.RackQuality.input_hash)).all()),
        "judged": dict(conn.execute(select(m.GearSetQuality.rack_serial, m.GearSetQuality.input_hash)).all()),
    }


def _frame(conn: Connection, stmt) -> pd.DataFrame:
    result = conn.execute(stmt)
    # Plain tuples: pandas inspects Row objects one by one, ten times slower.
    return pd.DataFrame([tuple(r) for r in result], columns=list(result.keys()))


def _products(designs: dict) -> tuple[dict[str, Product], dict[str, str]]:
    good, bad = {}, {}
    for pid, design in designs.items():
        try:
            good[pid] = stored_product(pid, design)
        except StoredDesignInvalid as exc:
            bad[pid] = str(exc)
    return good, bad


def _hash(*parts) -> str:
    payload = json.dumps([RULES_VERSION, PREDICTING_MODEL, *parts], sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(payload.encode()).hexdigest()


#: A bench run's column -> the plan's column suffix, per test (``rack_drive_at`` ...).
_RUN_FIELDS = {"id": "run_id", "series_path": "path", "started_at": "at", "station": "station", "sha256": "sha256"}


def plan_gear_sets(gear_sets: pd.DataFrame, runs: pd.DataFrame, reports: pd.DataFrame) -> pd.DataFrame:
    """Per rack with a report or a gear set (``serial``, NaN for a rack not assembled yet): its gear
    set's latest run of each test, station and bench day, its CMM report, its input hash."""
    latest_report = reports.sort_values(["measured_at", "id"]).groupby("rack_serial").tail(1)
    plan = gear_sets.merge(latest_report[["rack_serial", "product_id"]], on="rack_serial", how="outer",
                           suffixes=("", "_of_report"))
    plan["product_id"] = plan["product_id"].fillna(plan["product_id_of_report"])
    latest = runs.sort_values(["started_at", "id"]).groupby(["gear_set_serial", "test"]).tail(1)
    for test in ("rack_drive", "pinion_drive"):
        # A left merge, not Series.map: mapping through a test no run has (every gear set tested by
        # pinion drive alone) cast an empty datetime column to float and raised TypeError.
        mine = latest.loc[latest["test"] == test, ["gear_set_serial", *_RUN_FIELDS]]
        mine.columns = ["serial", *(f"{test}_{name}" for name in _RUN_FIELDS.values())]
        plan = plan.merge(mine, on="serial", how="left")
        plan[f"{test}_run_id"] = plan[f"{test}_run_id"].astype("Int64")
    # The rack-drive run names the day and station, as the dashboard's population does.
    has_rack = plan["rack_drive_run_id"].notna()
    plan["tested_at"] = pd.to_datetime(plan["rack_drive_at"].where(has_rack, plan["pinion_drive_at"]))
    plan["station"] = plan["rack_drive_station"].where(has_rack, plan["pinion_drive_station"])
    plan["tested_on"] = plan["tested_at"].dt.date
    plan["cmm_report_id"] = plan["rack_serial"].map(_chosen_reports(plan, reports)).astype("Int64")
    report_hash = reports.set_index("id")["input_hash"] if len(reports) else pd.Series(dtype=object)
    plan["input_hash"] = [
        _hash(_str(g), None if pd.isna(r) else report_hash.get(int(r)), _str(a), _str(b))
        for g, r, a, b in zip(plan["serial"], plan["cmm_report_id"], plan["rack_drive_sha256"],
                              plan["pinion_drive_sha256"])]
    return plan.reset_index(drop=True)


def _chosen_reports(plan: pd.DataFrame, reports: pd.DataFrame) -> pd.Series:
    """Rack serial -> its report id: the latest measured before its bench run, else its latest."""
    pairs = plan[["rack_serial", "tested_at"]].merge(reports[["id", "rack_serial", "measured_at"]], on="rack_serial")
    if pairs.empty:
        return pd.Series(dtype="Int64")
    # Ties in time go to the report ingested last (the CMM room sent a correction), as compute has it.
    pairs = pairs.sort_values(["measured_at", "id"])
    before = pairs[pairs["tested_at"].isna() | (pairs["measured_at"] < pairs["tested_at"])]
    chosen = pairs.groupby("rack_serial")["id"].last()
    chosen.update(before.groupby("rack_serial")["id"].last())
    return chosen


def _chunks(frame: pd.DataFrame, size: int) -> Iterator[pd.DataFrame]:
    for start in range(0, len(frame), size):
        yield frame.iloc[start:start + size]


def _racks(conn: Connection, report_ids: list[int], product_of: dict, products: dict) -> dict[int, RackGeometry]:
    """Report id -> the rack geometry its CMM values describe (one query per IN_CHUNK reports)."""
    CV = m.CmmValue
    frames = [_frame(conn, select(CV.report_id, CV.kind, CV.space, CV.value, CV.nominal, CV.attribute)
                     .where(CV.report_id.in_([int(i) for i in report_ids[i:i + IN_CHUNK]])))
              for i in range(0, len(report_ids), IN_CHUNK)]
    values = pd.concat(frames, ignore_index=True)
    racks = {}
    for pid, mine in pd.Series(product_of).groupby(lambda rid: product_of[rid]):
        ids, stacked = RackGeometry.stacked_from_cmm(values[values["report_id"].isin(mine.index)], products[pid],
                                                     report_ids=list(mine.index))
        racks |= {int(rid): stacked.row(i) for i, rid in enumerate(ids)}
    return racks


def _judge_chunk(engine: Engine, sessions, series: SeriesStore, chunk: pd.DataFrame, products: dict,
                 version_id: int) -> None:
    """Judge a chunk of racks and replace their rows in one transaction."""
    with_report = chunk[chunk["cmm_report_id"].notna()]
    report_ids = [int(r) for r in with_report["cmm_report_id"]]
    with engine.connect() as conn:
        racks = _racks(conn, report_ids, dict(zip(report_ids, with_report["product_id"])), products)
        classes = dict(conn.execute(select(m.RackQuality.cmm_report_id, m.RackQuality.overall_class)
                                    .where(m.RackQuality.cmm_report_id.in_(report_ids))).all())
    iso = {rid: None if classes.get(rid) is None else float(classes[rid]) for rid in report_ids}
    paths = [p for p in (*chunk["rack_drive_path"], *chunk["pinion_drive_path"]) if isinstance(p, str)]
    # Parquet reads release the GIL: a few threads keep the disk and the decoder busy together.
    with ThreadPoolExecutor(READ_THREADS) as pool:
        samples = dict(zip(paths, pool.map(lambda p: series.read_arrays(p, RUN_COLUMNS), paths)))
    flags = []
    for pid, mine in chunk.groupby("product_id"):
        flags += _predicted_rows(products[pid], mine, racks, iso, version_id)
        flags += _measured_rows(products[pid], mine, samples, iso)
    racks_done = chunk["rack_serial"].tolist()
    with sessions.begin() as session:
        session.execute(delete(m.QualityFlag).where(m.QualityFlag.rack_serial.in_(racks_done)))
        session.execute(delete(m.GearSetQuality).where(m.GearSetQuality.rack_serial.in_(racks_done)))
        # Core inserts of the tables: one executemany each, where the ORM's bulk path goes row by row.
        session.execute(insert(m.GearSetQuality.__table__), [_judged_row(row) for row in chunk.itertuples()])
        session.execute(insert(m.QualityFlag.__table__), flags)


def _predicted_rows(product: Product, plan: pd.DataFrame, racks: dict, iso: dict, version_id: int) -> list[dict]:
    """quality_flags rows of the CMM-only prediction: one vectorised model pass over the racks with a report."""
    source = f"predicted:{PREDICTING_MODEL}"
    known = plan[plan["cmm_report_id"].notna()]
    ids = [int(r) for r in known["cmm_report_id"]]
    rows = []
    for rack, serial, rid, flags in zip(known["rack_serial"], known["serial"], ids,
                                        predicted_flags(product, [racks[r] for r in ids], [iso[r] for r in ids],
                                                        source)):
        rows += [flag_row(rack, _str(serial), f, model_version_id=version_id, cmm_report_id=rid) for f in flags]
    for rack, serial in zip(*(plan.loc[plan["cmm_report_id"].isna(), c] for c in ("rack_serial", "serial"))):
        rows += [flag_row(rack, _str(serial), f, model_version_id=version_id)
                 for f in _unknown_flags(product, source, NO_REPORT)]
    return rows


def _measured_rows(product: Product, plan: pd.DataFrame, samples: dict, iso: dict) -> list[dict]:
    """quality_flags rows of the bench: each rack's latest runs, each flag naming the run it came from."""
    rows = []
    for row in plan.itertuples(index=False):
        rid = _int(row.cmm_report_id)
        runs = [(int(run_id), samples[path]) for run_id, path in
                ((row.rack_drive_run_id, row.rack_drive_path), (row.pinion_drive_run_id, row.pinion_drive_path))
                if not pd.isna(run_id)]
        rows += [flag_row(row.rack_serial, _str(row.serial), f, bench_run_id=run_id, cmm_report_id=rid)
                 for run_id, f in measured_flags(product, runs, iso.get(rid))]
    return rows


def _judged_row(row) -> dict:
    """The gear_set_quality row of one planned rack."""
    return {"rack_serial": row.rack_serial, "gear_set_serial": _str(row.serial), "product_id": row.product_id,
            "cmm_report_id": _int(row.cmm_report_id), "rack_drive_run_id": _int(row.rack_drive_run_id),
            "pinion_drive_run_id": _int(row.pinion_drive_run_id), "station": _str(row.station),
            "tested_on": None if pd.isna(row.tested_on) else row.tested_on, "input_hash": row.input_hash}


def _unknown_flags(product: Product, source: str, reason: str) -> list[Flag]:
    """Every check unknown for ``reason`` (the ISO class too: it needs the report)."""
    return [Flag(f.check, "unknown", None, f.limit, f.unit, f.source, reason)
            for f in functional_flags(product, {}, source=source)]


def _replace(sessions, model, key, ids: list, rows: list[dict]) -> None:
    with sessions.begin() as session:
        session.execute(delete(model).where(key.in_([int(i) for i in ids])))
        if rows:
            session.execute(insert(model.__table__), rows)


def _int(value) -> int | None:
    return None if pd.isna(value) else int(value)


def _str(value) -> str | None:
    return None if pd.isna(value) else str(value)

