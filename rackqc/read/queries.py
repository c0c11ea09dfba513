"""Every SQL statement the dashboard runs: SQLAlchemy Core selects, user input only as bound parameters.

Each function takes a Connection and returns plain data (pandas frames, dicts),
so pages never build SQL and tests run the same statements on SQLite and
PostgreSQL. Whatever could grow with the plant (the gear-set table, trends,
capability) is aggregated or paged in SQL: the dashboard never pulls a whole
population into Python.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import date, datetime, timedelta
from typing import Sequence

import pandas as pd
from sqlalchemy import Connection, case, func, inspect, literal, select
from sqlalchemy.orm import aliased
from sqlalchemy.sql import Select

from rackqc.db import models as m

#: What a gear-set serial may contain (the series store's own rule for folder names).
SERIAL_PATTERN = re.compile(r"[A-Za-z0-9_.\-]{1,64}")
#: Rows one page of the gear-set table may ask for: the grid's block size, with room to spare.
MAX_PAGE_ROWS = 500
UNUSABLE_ATTRIBUTES = (129, 255, 256)


def is_serial_text(text: str) -> bool:
    """True when ``text`` could be (part of) a serial; the search itself binds whatever it gets."""
    return bool(SERIAL_PATTERN.fullmatch(text or ""))


# --- the population -----------------------------------------------------------------------

def _latest_run_id(test: str):
    """Per gear set, the id of its latest run of ``test`` (a retest replaces the first attempt).

    Correlated, so each gear set costs one lookup in ix_bench_runs_gear_set_test: a grouped
    subquery joined to 100,000 gear sets made SQLite rescan it per row.
    """
    return (select(func.max(m.BenchRun.id)).where(m.BenchRun.gear_set_serial == m.GearSet.serial,
                                                  m.BenchRun.test == test)
            .correlate(m.GearSet).scalar_subquery())


@dataclass(frozen=True)
class Population:
    """The joined gear-set view every population query starts from: each gear set with its latest
    rack-drive and pinion-drive runs and its rack's batch."""

    rack: object
    pinion: object
    batch: object

    @classmethod
    def build(cls) -> "Population":
        batch = (select(func.max(m.CmmReport.batch)).where(m.CmmReport.rack_serial == m.GearSet.rack_serial)
                 .correlate(m.GearSet).scalar_subquery())
        return cls(aliased(m.BenchRun, name="rd"), aliased(m.BenchRun, name="pd"), batch)

    def columns(self) -> dict:
        """Grid column id -> SQL expression (the only columns a user may sort by)."""
        rd, pd_ = self.rack, self.pinion
        return {
            "serial": m.GearSet.serial, "rack_serial": m.GearSet.rack_serial,
            "pinion_serial": m.GearSet.pinion_serial, "product": m.GearSet.product_id,
            "batch": self.batch, "station": rd.station, "tested_at": rd.started_at,
            "yoke_pp_um": rd.yoke_pp_um, "roll_pp_deg": rd.roll_pp_deg,
            "rack_force_max_N": rd.rack_force_max_N, "pinion_torque_max_Nm": pd_.pinion_torque_max_Nm,
        }

    def select_from(self, *columns, pinion: bool = True) -> Select:
        """``columns`` over every gear set; ``pinion=False`` leaves out the pinion-drive lookup when
        nothing reads it (one index lookup per gear set less)."""
        stmt = (select(*columns).select_from(m.GearSet)
                .outerjoin(self.rack, self.rack.id == _latest_run_id("rack_drive")))
        return stmt.outerjoin(self.pinion, self.pinion.id == _latest_run_id("pinion_drive")) if pinion else stmt


@dataclass(frozen=True)
class Filters:
    """What a user may narrow a population to; every field goes into SQL as a bound parameter."""

    serial_contains: str = ""
    day_from: date | None = None
    day_to: date | None = None
    batch: str | None = None
    station: str | None = None

    @property
    def serial_only(self) -> bool:
        return not (self.day_from or self.day_to or self.batch or self.station)

    def where(self, pop: Population) -> list:
        out = []
        if self.serial_contains:
            # autoescape: a '%' or '_' typed by the user is a literal character, not a wildcard.
            out.append(m.GearSet.serial.icontains(self.serial_contains, autoescape=True))
        if self.day_from or self.day_to:
            lo = _midnight(self.day_from) if self.day_from else None
            hi = _midnight(self.day_to) + timedelta(days=1) if self.day_to else None
            runs = m.BenchRun.started_at
            # The index on bench_runs.started_at narrows 100,000 gear sets to a few nights' before
            # the latest-run lookups; the latest run itself must still fall into the days.
            in_days = [c for c in (runs >= lo if lo else None, runs < hi if hi else None) if c is not None]
            out.append(m.GearSet.serial.in_(select(m.BenchRun.gear_set_serial).where(*in_days)))
            out += [pop.rack.started_at >= lo] if lo else []
            out += [pop.rack.started_at < hi] if hi else []
        if self.batch:
            out.append(pop.batch == self.batch)
        if self.station:
            out.append(pop.rack.station == self.station)
        return out


def _midnight(day: date) -> datetime:
    return datetime(day.year, day.month, day.day)


def gear_set_page(conn: Connection, filters: Filters, start: int, end: int,
                  sort: Sequence[tuple[str, str]] = (), extra: dict | None = None,
                  default_order: Sequence = (), where: Sequence = ()) -> tuple[pd.DataFrame, int]:
    """Rows ``start``..``end`` of the gear-set table and the number of matching gear sets.

    sort: (column id, "asc" | "desc") pairs; ids outside :meth:`Population.columns` (and ``extra``,
    more column id -> SQL expression) are ignored, so a request can never name a column of its own.
    default_order: what the rows are ordered by when ``sort`` names nothing; where: more conditions.
    """
    pop = Population.build()
    cols = {**pop.columns(), **(extra or {})}
    where = [*filters.where(pop), *where]
    start = max(int(start), 0)
    size = min(max(int(end) - start, 0), MAX_PAGE_ROWS)
    order = [cols[c].desc() if d == "desc" else cols[c].asc() for c, d in sort if c in cols] or list(default_order)
    stmt = (pop.select_from(*(col.label(name) for name, col in cols.items())).where(*where)
            .order_by(*order, m.GearSet.serial).offset(start).limit(size))
    rows = pd.DataFrame(conn.execute(stmt).mappings().all(), columns=list(cols))
    # Counting by serial alone needs no run lookups: the common case of the table stays cheap.
    counted = (select(func.count()).select_from(m.GearSet) if filters.serial_only
               else pop.select_from(func.count(), pinion=False))
    total = conn.execute(counted.where(*where)).scalar_one()
    return rows, int(total)


def counts(conn: Connection) -> dict:
    """Gear sets, bench runs and racks in the store."""
    def n(model) -> int:
        return int(conn.execute(select(func.count()).select_from(model)).scalar_one())

    return {"gear_sets": n(m.GearSet), "bench_runs": n(m.BenchRun), "racks": n(m.Rack)}


def test_days(conn: Connection, limit: int = 120) -> list[date]:
    """Days with bench runs, latest first.

    A loose index scan: from the latest run, each step asks ix_bench_runs_started_at for the
    latest run before that run's day, one lookup per day listed. Grouping every run by its
    date read all 200,000 runs of 100,000 gear sets on each visit of the overview.
    """
    runs = m.BenchRun.started_at
    days = select(func.max(runs).label("at")).cte("days", recursive=True)
    before = select(func.max(runs)).where(runs < func.date(days.c.at)).scalar_subquery()
    days = days.union_all(select(before).where(days.c.at.is_not(None)))
    rows = conn.execute(select(func.date(days.c.at)).where(days.c.at.is_not(None)).limit(limit)).scalars().all()
    return [_as_date(d) for d in rows]


def distinct_values(conn: Connection, what: str) -> list[str]:
    """The batches or stations seen, for filter drop-downs."""
    column = {"batch": m.CmmReport.batch, "station": m.BenchRun.station}[what]
    return [v for v in conn.execute(select(column).where(column.is_not(None)).distinct().order_by(column))
            .scalars()]


#: Groups a trend shows at most: the latest days or batches (older ones are the statistics page's).
TREND_GROUPS = 60


def trend(conn: Connection, by: str, limits: dict[str, tuple[float, float]], filters: Filters = Filters(),
          groups: int = TREND_GROUPS) -> pd.DataFrame:
    """Per day, station or batch: gear sets tested, mean and max yoke and roll peak-to-peak,
    and how many exceed the drawing's limit (per product: limits is product id -> (yoke µm, roll deg)).
    Days and batches: the latest ``groups`` of them.

    The stored peak-to-peak is over the whole run, the flags' is per stroke (rackqc.pipeline.quality.flags):
    this is the trend of a summary, the verdict per gear set is on its own page.
    """
    pop = Population.build()
    rd = pop.rack
    group = {"day": func.date(rd.started_at), "station": rd.station, "batch": pop.batch}[by]
    where = filters.where(pop)
    if by == "day":
        days = test_days(conn, groups)
        where += Filters(day_from=min(days)).where(pop) if days else []
    elif by == "batch":
        latest = (select(m.CmmReport.batch).where(m.CmmReport.batch.is_not(None)).group_by(m.CmmReport.batch)
                  .order_by(func.max(m.CmmReport.measured_at).desc()).limit(groups))
        # Racks without a batch (CALYPSO reports carry none) stay in, as one "(none)" group.
        where.append(pop.batch.in_(latest) | pop.batch.is_(None))
    frames = []
    for product, (yoke_max, roll_max) in limits.items():
        stmt = (pop.select_from(group.label("group"), func.count().label("n"),
                                func.avg(rd.yoke_pp_um).label("yoke_pp_mean_um"),
                                func.max(rd.yoke_pp_um).label("yoke_pp_max_um"),
                                func.avg(rd.roll_pp_deg).label("roll_pp_mean_deg"),
                                func.sum(case((rd.yoke_pp_um > yoke_max, 1), else_=0)).label("yoke_over"),
                                func.sum(case((rd.roll_pp_deg > roll_max, 1), else_=0)).label("roll_over"),
                                pinion=False)
                .where(rd.id.is_not(None), m.GearSet.product_id == product, *where)
                .group_by(group).order_by(group))
        frame = pd.DataFrame(conn.execute(stmt).mappings().all())
        if not frame.empty:
            frames.append(frame.assign(product=product))
    columns = ["group", "n", "yoke_pp_mean_um", "yoke_pp_max_um", "roll_pp_mean_deg", "yoke_over", "roll_over",
               "product"]
    out = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=columns)
    if by == "day":
        out["group"] = [str(_as_date(g)) for g in out["group"]]
    return out


# --- one gear set -------------------------------------------------------------------------

def gear_set(conn: Connection, serial: str) -> dict | None:
    """Serials and product of one gear set, or None when the store has no such gear set."""
    g = m.GearSet
    row = conn.execute(select(g.serial, g.rack_serial, g.pinion_serial, g.product_id)
                       .where(g.serial == serial)).mappings().first()
    return dict(row) if row is not None else None


RUN_COLUMNS = ("id", "gear_set_serial", "test", "station", "operator", "started_at", "sample_rate_hz",
               "n_samples", "duration_s", "series_path", "source_file")


def bench_runs(conn: Connection, serials: Sequence[str]) -> pd.DataFrame:
    """Every run of the given gear sets, oldest first."""
    cols = [getattr(m.BenchRun, c) for c in RUN_COLUMNS]
    stmt = select(*cols).where(m.BenchRun.gear_set_serial.in_(list(serials))).order_by(m.BenchRun.started_at)
    return pd.DataFrame(conn.execute(stmt).mappings().all(), columns=list(RUN_COLUMNS))


def latest_runs(conn: Connection, serials: Sequence[str]) -> pd.DataFrame:
    """The latest run of each test of the given gear sets, with their rack serial and product."""
    latest = (select(func.max(m.BenchRun.id).label("id"))
              .where(m.BenchRun.gear_set_serial.in_(list(serials)))
              .group_by(m.BenchRun.gear_set_serial, m.BenchRun.test).subquery())
    cols = [getattr(m.BenchRun, c) for c in RUN_COLUMNS]
    stmt = (select(*cols, m.GearSet.rack_serial, m.GearSet.product_id)
            .join(latest, m.BenchRun.id == latest.c.id)
            .join(m.GearSet, m.GearSet.serial == m.BenchRun.gear_set_serial)
            .order_by(m.BenchRun.gear_set_serial, m.BenchRun.test))
    return pd.DataFrame(conn.execute(stmt).mappings().all(), columns=[*RUN_COLUMNS, "rack_serial", "product_id"])


REPORT_COLUMNS = ("id", "rack_serial", "product_id", "measured_at", "batch", "operator", "machine", "source_file")


def cmm_reports(conn: Connection, rack_serials: Sequence[str]) -> pd.DataFrame:
    """Every CMM report of the given racks, oldest first."""
    cols = [getattr(m.CmmReport, c) for c in REPORT_COLUMNS]
    stmt = (select(*cols).where(m.CmmReport.rack_serial.in_(list(rack_serials)))
            .order_by(m.CmmReport.rack_serial, m.CmmReport.measured_at))
    return pd.DataFrame(conn.execute(stmt).mappings().all(), columns=list(REPORT_COLUMNS))


VALUE_COLUMNS = ("report_id", "key", "kind", "space", "value", "nominal", "lower_limit", "upper_limit", "unit",
                 "attribute")


def cmm_values(conn: Connection, report_ids: Sequence[int]) -> pd.DataFrame:
    """The characteristics of the given CMM reports (the long table of ``records.CMM_COLUMNS``, in part)."""
    cols = [getattr(m.CmmValue, c) for c in VALUE_COLUMNS]
    stmt = (select(*cols).where(m.CmmValue.report_id.in_([int(i) for i in report_ids]))
            .order_by(m.CmmValue.report_id, m.CmmValue.space, m.CmmValue.kind))
    return pd.DataFrame(conn.execute(stmt).mappings().all(), columns=list(VALUE_COLUMNS))


def products(conn: Connection) -> dict[str, dict]:
    """Product id -> its validated design (as the product file gave it)."""
    return {pid: design for pid, design in conn.execute(select(m.Product.id, m.Product.design))}


# --- model versions (stored by the compute stage) ---------------------------------------------

def model_version_errors(conn: Connection) -> pd.DataFrame:
    """Per model version: runs predicted, and the mean and worst model error per channel
    (RMS of measured − predicted after one offset per run, as the compute stage stores it)."""
    mv, p = m.ModelVersion, m.Prediction
    channels = {"yoke": p.yoke_rms_um, "roll": p.roll_rms_deg, "force": p.force_rms_N, "torque": p.torque_rms_Nm}
    stmt = (select(mv.name.label("version"), mv.model, mv.created_at, func.count(p.id).label("runs"),
                   *(func.avg(col).label(f"{c}_mean") for c, col in channels.items()),
                   *(func.max(col).label(f"{c}_max") for c, col in channels.items()))
            .join(p, (p.model_version_id == mv.id) & (p.status == "ok"))
            .group_by(mv.id, mv.name, mv.model, mv.created_at).order_by(mv.created_at, mv.id))
    return pd.DataFrame(conn.execute(stmt).mappings().all())


def stored_predictions(conn: Connection, run_ids: Sequence[int]) -> pd.DataFrame:
    """The compute stage's predictions of the given bench runs: one row per run and model version."""
    p, mv = m.Prediction, m.ModelVersion
    stmt = (select(p.bench_run_id, mv.name.label("version"), p.status, p.error, p.series_path, p.cmm_report_id)
            .join(mv, mv.id == p.model_version_id).where(p.bench_run_id.in_([int(i) for i in run_ids]))
            .order_by(p.bench_run_id, mv.id))
    return pd.DataFrame(conn.execute(stmt).mappings().all(),
                        columns=["bench_run_id", "version", "status", "error", "series_path", "cmm_report_id"])


# --- statistics ---------------------------------------------------------------------------

def _filtered_racks(pop: Population, filters: Filters):
    return pop.select_from(m.GearSet.rack_serial, pinion=False).where(*filters.where(pop))


def capability(conn: Connection, filters: Filters = Filters()) -> pd.DataFrame:
    """Per CMM characteristic kind, over every usable value of the filtered racks' reports:
    n, mean and standard deviation of (value − nominal), and the tolerance (limit − nominal).

    Moments are summed in SQL (no standard deviation function is common to SQLite and PostgreSQL).
    """
    pop = Population.build()
    v = m.CmmValue
    dev = v.value - v.nominal
    stmt = (select(v.kind, func.min(v.unit).label("unit"), func.count().label("n"),
                   func.avg(dev).label("mean"), func.avg(dev * dev).label("mean_square"),
                   func.min(v.lower_limit - v.nominal).label("lower"),
                   func.max(v.upper_limit - v.nominal).label("upper"))
            .join(m.CmmReport, m.CmmReport.id == v.report_id)
            .where(v.value.is_not(None), v.nominal.is_not(None), v.upper_limit.is_not(None),
                   v.lower_limit.is_not(None), v.attribute.not_in(UNUSABLE_ATTRIBUTES),
                   m.CmmReport.rack_serial.in_(_filtered_racks(pop, filters)))
            .group_by(v.kind).order_by(v.kind))
    return pd.DataFrame(conn.execute(stmt).mappings().all(),
                        columns=["kind", "unit", "n", "mean", "mean_square", "lower", "upper"])


def latest_reports(conn: Connection, filters: Filters, limit: int) -> tuple[pd.DataFrame, int]:
    """The latest CMM report of each filtered rack (at most ``limit`` racks) and how many racks match."""
    pop = Population.build()
    racks = _filtered_racks(pop, filters)
    latest = (select(func.max(m.CmmReport.id).label("id")).where(m.CmmReport.rack_serial.in_(racks))
              .group_by(m.CmmReport.rack_serial).subquery())
    total = int(conn.execute(select(func.count()).select_from(latest)).scalar_one())
    cols = [getattr(m.CmmReport, c) for c in REPORT_COLUMNS]
    stmt = (select(*cols).join(latest, m.CmmReport.id == latest.c.id)
            .order_by(m.CmmReport.measured_at.desc()).limit(limit))
    return pd.DataFrame(conn.execute(stmt).mappings().all(), columns=list(REPORT_COLUMNS)), total


def latest_gear_sets(conn: Connection, filters: Filters, limit: int) -> tuple[list[str], int]:
    """Serials of the latest tested gear sets matching ``filters`` (at most ``limit``) and how many match."""
    pop = Population.build()
    where = [pop.rack.id.is_not(None), *filters.where(pop)]
    stmt = (pop.select_from(m.GearSet.serial, pinion=False).where(*where)
            .order_by(pop.rack.started_at.desc()).limit(limit))
    total = int(conn.execute(pop.select_from(func.count(), pinion=False).where(*where)).scalar_one())
    return list(conn.execute(stmt).scalars()), total


# --- stored quality (the quality stage's tables, rackqc.pipeline.quality.run) ----------------------

#: The functional checks in the order the pages show them.
CHECKS = ("yoke_clearance", "rack_force", "pinion_torque", "rack_roll", "iso1328_grade")


def has_quality(conn: Connection) -> bool:
    """Whether the store has the quality stage's tables (a store last migrated before 0003 has not;
    the dashboard is read-only and never migrates)."""
    return inspect(conn).has_table(m.QualityFlag.__tablename__)


def _judged(filters: Filters) -> list:
    """Bench-tested gear sets of the selection, on gear_set_quality's own indexed day and station
    (the day and station of the latest rack-drive run, as Population means them) and the batch of
    the report they were judged from. The tables, not the views: a night is an index range here,
    where a view would group every gear set of the store first."""
    g, f = m.GearSetQuality, filters
    out = [g.tested_on.is_not(None)]
    out += [g.tested_on >= f.day_from] if f.day_from else []
    out += [g.tested_on <= f.day_to] if f.day_to else []
    out += [g.station == f.station] if f.station else []
    out += [g.cmm_report_id.in_(select(m.CmmReport.id).where(m.CmmReport.batch == f.batch))] if f.batch else []
    return out


def quality_summary(conn: Connection, filters: Filters) -> pd.DataFrame:
    """One row per bench-tested gear set of the selection: serial, the analytical model's stored yoke
    error on its latest rack-drive run (µm) and each check's stored measured status."""
    g, fl, p, mv = m.GearSetQuality, m.QualityFlag, m.Prediction, m.ModelVersion
    error = (select(p.yoke_rms_um).join(mv, mv.id == p.model_version_id)
             .where(p.bench_run_id == g.rack_drive_run_id, p.status == "ok", mv.name == "analytical")
             .correlate(g).scalar_subquery())
    if not has_quality(conn):
        return pd.DataFrame(columns=["serial", "model_error_um", *CHECKS])
    statuses = [func.max(case((fl.check_name == check, fl.status))).label(check) for check in CHECKS]
    stmt = (select(g.gear_set_serial.label("serial"), error.label("model_error_um"), *statuses)
            .join(fl, (fl.rack_serial == g.rack_serial) & (fl.source == "measured")).where(*_judged(filters))
            .group_by(g.rack_serial, g.gear_set_serial, g.rack_drive_run_id).order_by(g.gear_set_serial))
    return pd.DataFrame(conn.execute(stmt).all(), columns=["serial", "model_error_um", *CHECKS])


def stored_classes(conn: Connection, filters: Filters) -> pd.Series:
    """The stored ISO 1328-1 class of each selected gear set's rack (12: worse than 11, NaN: unknown)."""
    g, rq = m.GearSetQuality, m.RackQuality
    if not has_quality(conn):
        return pd.Series(dtype=float)
    stmt = (select(rq.overall_class).select_from(g).outerjoin(rq, rq.cmm_report_id == g.cmm_report_id)
            .where(*_judged(filters)))
    return pd.Series(conn.execute(stmt).scalars().all(), dtype=float)


def stored_flag_counts(conn: Connection, filters: Filters, source: str = "measured") -> pd.DataFrame:
    """Gear sets per check and status of the selection, counted in SQL."""
    g, fl = m.GearSetQuality, m.QualityFlag
    if not has_quality(conn):
        return pd.DataFrame(columns=["check_name", "status", "n"])
    stmt = (select(fl.check_name, fl.status, func.count().label("n")).join(g, g.rack_serial == fl.rack_serial)
            .where(fl.source == source, *_judged(filters)).group_by(fl.check_name, fl.status))
    return pd.DataFrame(conn.execute(stmt).all(), columns=["check_name", "status", "n"])


def _as_date(value) -> date:
    if isinstance(value, datetime):
        return value.date()
    if isinstance(value, date):
        return value
    return date.fromisoformat(str(value)[:10])



# --- listings (rackqc list) -------------------------------------------------------------------

#: What ``rackqc list`` may narrow gear sets to by their measured verdict (docs/queries.md, "Verdict").
VERDICTS = ("pass", "fail", "unknown")


def _verdict(rack_serial):
    """The measured verdict of the rack's stored flags (fail if any check fails, unknown if any is
    unknown, else pass; NULL before the quality stage judged it), as the gear_set_summary view says."""
    fl = m.QualityFlag
    n_status = lambda status: func.sum(case((fl.status == status, 1), else_=0))   # noqa: E731
    return (select(case((func.count() == 0, None), (n_status("fail") > 0, "fail"),
                        (n_status("unknown") > 0, "unknown"), else_="pass"))
            .where(fl.rack_serial == rack_serial, fl.source == "measured").scalar_subquery())


#: The columns of :func:`gear_set_list`, in the order ``rackqc list`` shows them.
GEAR_SET_LIST_COLUMNS = ("serial", "rack_serial", "product", "station", "tested_at", "yoke_pp_um", "verdict")


def gear_set_list(conn: Connection, filters: Filters = Filters(), verdict: str | None = None,
                  limit: int = 50) -> tuple[pd.DataFrame, int]:
    """The latest tested gear sets of the selection (at most ``limit``, latest first; untested
    ones last) with their measured verdict, and how many gear sets match."""
    pop = Population.build()
    cols = pop.columns()
    judged = _verdict(m.GearSet.rack_serial)
    where = [*filters.where(pop), *([judged == verdict] if verdict else [])]
    picked = {name: cols[name] for name in GEAR_SET_LIST_COLUMNS if name != "verdict"}
    stmt = (pop.select_from(*(c.label(n) for n, c in picked.items()), judged.label("verdict"), pinion=False)
            .where(*where).order_by(pop.rack.started_at.desc().nulls_last(), m.GearSet.serial).limit(limit))
    rows = pd.DataFrame(conn.execute(stmt).mappings().all(), columns=list(GEAR_SET_LIST_COLUMNS))
    total = int(conn.execute(pop.select_from(func.count(), pinion=False).where(*where)).scalar_one())
    return rows, total


#: The columns of :func:`rack_list`.
RACK_LIST_COLUMNS = ("rack_serial", "product", "reports", "measured_at", "iso_class", "gear_set")


def rack_list(conn: Connection, filters: Filters = Filters(), limit: int = 50) -> tuple[pd.DataFrame, int]:
    """The latest measured racks (at most ``limit``): CMM reports, the latest one's time and stored
    ISO 1328-1 overall class (12: worse than 11), the gear set it went into; and how many racks match.
    ``filters`` other than the serial narrow to racks of bench-tested gear sets, as elsewhere."""
    r, rep = m.Rack, m.CmmReport
    latest = (select(rep.rack_serial, func.count().label("reports"), func.max(rep.id).label("report_id"),
                     func.max(rep.measured_at).label("measured_at")).group_by(rep.rack_serial).subquery())
    where = [] if filters.serial_only else [r.serial.in_(_filtered_racks(Population.build(), filters))]
    if filters.serial_contains:
        where.append(r.serial.icontains(filters.serial_contains, autoescape=True))
    klass = (select(m.RackQuality.overall_class).where(m.RackQuality.cmm_report_id == latest.c.report_id)
             .scalar_subquery())
    gear_set = select(func.max(m.GearSet.serial)).where(m.GearSet.rack_serial == r.serial).scalar_subquery()
    stmt = (select(r.serial.label("rack_serial"), r.product_id.label("product"),
                   func.coalesce(latest.c.reports, 0).label("reports"), latest.c.measured_at,
                   klass.label("iso_class"), gear_set.label("gear_set"))
            .outerjoin(latest, latest.c.rack_serial == r.serial).where(*where)
            .order_by(latest.c.measured_at.desc().nulls_last(), r.serial).limit(limit))
    rows = pd.DataFrame(conn.execute(stmt).mappings().all(), columns=list(RACK_LIST_COLUMNS))
    total = int(conn.execute(select(func.count()).select_from(r).where(*where)).scalar_one())
    return rows, total


#: The columns of :func:`day_list`.
DAY_LIST_COLUMNS = ("day", "gear_sets", "stations", "pass", "fail", "unknown")


def day_list(conn: Connection, filters: Filters = Filters(), limit: int = 60) -> pd.DataFrame:
    """Per bench day of the judged gear sets (latest first, at most ``limit`` days): gear sets
    tested, stations, and gear sets per measured verdict (the quality stage's tables)."""
    g = m.GearSetQuality
    if not has_quality(conn):
        return pd.DataFrame(columns=list(DAY_LIST_COLUMNS))
    judged = select(g.tested_on, g.station, _verdict(g.rack_serial).label("verdict")).where(
        g.gear_set_serial.is_not(None), *_judged(filters)).subquery()
    n = lambda v: func.sum(case((judged.c.verdict == v, 1), else_=0)).label(v)   # noqa: E731
    stmt = (select(judged.c.tested_on.label("day"), func.count().label("gear_sets"),
                   func.count(judged.c.station.distinct()).label("stations"), *(n(v) for v in VERDICTS))
            .group_by(judged.c.tested_on).order_by(judged.c.tested_on.desc()).limit(limit))
    rows = pd.DataFrame(conn.execute(stmt).mappings().all(), columns=list(DAY_LIST_COLUMNS))
    rows["day"] = [_as_date(d) for d in rows["day"]]
    return rows


# --- tolerance design (rackqc.design) ------------------------------------------------------------

#: rack_quality class columns a tolerance what-if gates on.
CLASS_COLUMNS = ("single_pitch_class", "cumulative_pitch_class", "helix_slope_l_class", "helix_slope_r_class",
                 "profile_slope_l_class", "profile_slope_r_class")


def judged_gear_sets(conn: Connection, product_id: str) -> pd.DataFrame:
    """Every bench-tested gear set of ``product_id`` the quality stage judged: serial, the CMM report it
    was judged from, its bench day, each check's stored measured status and its rack's stored classes
    (rack_quality; NaN where unknown). One row per gear set, oldest bench day first."""
    g, fl, rq = m.GearSetQuality, m.QualityFlag, m.RackQuality
    columns = ["serial", "rack_serial", "cmm_report_id", "tested_on", *CHECKS, *CLASS_COLUMNS]
    if not has_quality(conn):
        return pd.DataFrame(columns=columns)
    statuses = [func.max(case((fl.check_name == check, fl.status))).label(check) for check in CHECKS]
    classes = [func.max(getattr(rq, c)).label(c) for c in CLASS_COLUMNS]
    stmt = (select(g.gear_set_serial, g.rack_serial, g.cmm_report_id, g.tested_on, *statuses, *classes)
            .join(fl, (fl.rack_serial == g.rack_serial) & (fl.source == "measured"))
            .outerjoin(rq, rq.cmm_report_id == g.cmm_report_id)
            .where(g.product_id == product_id, g.tested_on.is_not(None), g.gear_set_serial.is_not(None))
            .group_by(g.rack_serial, g.gear_set_serial, g.cmm_report_id, g.tested_on)
            .order_by(g.tested_on, g.gear_set_serial))
    frame = pd.DataFrame(conn.execute(stmt).all(), columns=columns)
    frame["tested_on"] = [_as_date(d) for d in frame["tested_on"]]
    return frame


def flag_values(conn: Connection, product_id: str) -> pd.DataFrame:
    """The stored value of every measured and predicted functional flag of ``product_id``'s bench-tested
    gear sets: rack serial, check, source, status, value (a peak-to-peak), value_lo/value_hi (a band's
    min and max magnitude); NULL where the flag is unknown."""
    g, fl = m.GearSetQuality, m.QualityFlag
    columns = ["rack_serial", "check_name", "source", "status", "value", "value_lo", "value_hi"]
    if not has_quality(conn):
        return pd.DataFrame(columns=columns)
    stmt = (select(*(getattr(fl, c) for c in columns)).join(g, g.rack_serial == fl.rack_serial)
            .where(g.product_id == product_id, g.tested_on.is_not(None), fl.check_name != "iso1328_grade")
            .order_by(fl.rack_serial, fl.check_name, fl.source))
    return pd.DataFrame(conn.execute(stmt).all(), columns=columns)


# --- verdicts, classes and flags as the quality stage stored them (the pages judge nothing) ----

#: A gear set's verdict from its stored measured flags: the worst check decides (fail < unknown < pass).
VERDICT_RANK = {"fail": 0, "unknown": 1, "pass": 2}
#: The verdict of a gear set the quality stage has not judged yet (no stored flag).
NOT_JUDGED = "not judged"


def verdict_columns() -> dict:
    """Grid column id -> SQL expression: the stored verdict's rank (0 fail, 1 unknown, 2 pass, 3 not
    judged) and the stored ISO 1328-1 class of the report the gear set was judged from.

    Correlated on the gear set, each one lookup in an index (ix_quality_flags_gear_set_serial,
    gear_set_quality's unique serial) per row of the page. Not for ORDER BY: sorting by them
    evaluates them for every gear set (2.5 s over 60,000); :func:`verdict_page` pages by bucket.
    """
    fl, g, rq = m.QualityFlag, m.GearSetQuality, m.RackQuality
    rank = case(*((fl.status == s, r) for s, r in VERDICT_RANK.items()), else_=1)
    verdict = (select(func.min(rank)).where(fl.gear_set_serial == m.GearSet.serial, fl.source == "measured")
               .correlate(m.GearSet).scalar_subquery())
    iso = (select(rq.overall_class).join(g, g.cmm_report_id == rq.cmm_report_id)
           .where(g.gear_set_serial == m.GearSet.serial).correlate(m.GearSet).scalar_subquery())
    return {"verdict_rank": func.coalesce(verdict, len(VERDICT_RANK)), "iso_class": iso}


def _with_status(*statuses: str):
    """Serials of the gear sets with a stored measured flag of one of ``statuses`` (a subquery that
    walks ix_quality_flags_check_source_status: a few failures, not every gear set)."""
    fl = m.QualityFlag
    return select(fl.gear_set_serial).where(fl.check_name.in_(CHECKS), fl.source == "measured",
                                            fl.status.in_(statuses), fl.gear_set_serial.is_not(None))


def _failures_first(conn: Connection, filters: Filters, start: int, end: int, extra: dict
                    ) -> tuple[pd.DataFrame, int]:
    """Rows start..end of the gear sets that failed, then those unknown, then the rest, each bucket
    newest serial first: one indexed page per bucket the window touches, never a sort of them all."""
    failed, unsure = _with_status("fail"), _with_status("unknown")
    buckets = [[m.GearSet.serial.in_(failed)],
               [m.GearSet.serial.in_(unsure), m.GearSet.serial.not_in(failed)],
               [m.GearSet.serial.not_in(_with_status("fail", "unknown"))]]
    frames, seen = [], 0   # seen: gear sets in the buckets before this one
    for where in buckets:
        lo = max(int(start) - seen, 0)   # this bucket's first row the window wants
        hi = int(end) - seen             # one past its last (beyond its size: the page is shorter)
        rows, n = gear_set_page(conn, filters, lo, max(hi, lo), extra=extra,
                                default_order=(m.GearSet.serial.desc(),), where=where)
        frames.append(rows)
        seen += n
    shown = [f for f in frames if not f.empty]
    return (pd.concat(shown, ignore_index=True) if shown else frames[0]), seen


def verdict_page(conn: Connection, filters: Filters, start: int, end: int,
                 sort: Sequence[tuple[str, str]] = ()) -> tuple[pd.DataFrame, int]:
    """:func:`gear_set_page` with each gear set's stored verdict (``verdict``), ISO class and failing
    checks (``failing``: stored flags that are not a pass, worst first); failures first, then unknown,
    then the rest (newest serial first in each) unless ``sort`` says otherwise."""
    if not has_quality(conn):
        rows, total = gear_set_page(conn, filters, start, end, sort)
        return rows.assign(verdict=NOT_JUDGED, iso_class=None, failing=[[] for _ in range(len(rows))]), total
    extra = verdict_columns()
    known = {**Population.build().columns()}
    asked = [(c, d) for c, d in sort if c in known]
    rows, total = (gear_set_page(conn, filters, start, end, asked, extra) if asked
                   else _failures_first(conn, filters, start, end, extra))
    names = {r: s for s, r in VERDICT_RANK.items()}
    flags = stored_flags(conn, rows["serial"].tolist(), source="measured")
    bad = flags[flags["status"] != "pass"].sort_values("status", key=lambda s: s.map(VERDICT_RANK))
    failing = {serial: part.to_dict("records") for serial, part in bad.groupby("gear_set_serial")}
    return rows.assign(verdict=[names.get(int(r), NOT_JUDGED) for r in rows["verdict_rank"]],
                       failing=[failing.get(s, []) for s in rows["serial"]]), total


FLAG_COLUMNS = ("gear_set_serial", "rack_serial", "check_name", "source", "status", "value", "value_lo", "value_hi",
                "limit_lo", "limit_hi", "unit", "reason", "model_version_id", "bench_run_id", "cmm_report_id")


def stored_flags(conn: Connection, serials: Sequence[str], source: str | None = None) -> pd.DataFrame:
    """The quality stage's stored flags of the given gear sets (``source`` "measured" or "predicted",
    or both), in :data:`CHECKS` order; an empty frame in a store without the quality tables."""
    if not has_quality(conn):
        return pd.DataFrame(columns=[*FLAG_COLUMNS, "model_version"])
    fl, mv = m.QualityFlag, m.ModelVersion
    stmt = (select(*(getattr(fl, c) for c in FLAG_COLUMNS), mv.name.label("model_version"))
            .outerjoin(mv, mv.id == fl.model_version_id).where(fl.gear_set_serial.in_(list(serials))))
    stmt = stmt.where(fl.source == source) if source else stmt
    frame = pd.DataFrame(conn.execute(stmt).mappings().all(), columns=[*FLAG_COLUMNS, "model_version"])
    order = {c: i for i, c in enumerate(CHECKS)}
    return frame.sort_values(["gear_set_serial", "check_name"], key=lambda s: s.map(order) if s.name == "check_name"
                             else s, ignore_index=True)


def stored_rack_quality(conn: Connection, serial: str) -> dict | None:
    """The stored ISO 1328-1 deviations and classes of the report gear set ``serial`` was judged
    from (a ``rack_quality`` row and its ``cmm_report_id``), or None where nothing is stored."""
    if not has_quality(conn):
        return None
    g, rq = m.GearSetQuality, m.RackQuality
    row = conn.execute(select(rq).join(g, g.cmm_report_id == rq.cmm_report_id)
                       .where(g.gear_set_serial == serial)).mappings().first()
    return dict(row) if row is not None else None


def version_run_errors(conn: Connection, serials: Sequence[str] | None = None, filters: Filters | None = None
                       ) -> pd.DataFrame:
    """Per stored model version and bench run of the selection: the stored model error of each channel
    (``yoke_rms_um`` ...), the version's effects and ``params_source`` (baselines in sample, versions
    with effects out of sample: docs/models.md). ``serials`` or ``filters`` narrow the gear sets."""
    mv, p = m.ModelVersion, m.Prediction
    # ``status || ''``: not a column SQLite can look up in ix_predictions_status, which it otherwise
    # picks (no statistics) and walks for every ok prediction of the year: 0.58 s for one gear set
    # of 730,000 instead of its few rows through ix_predictions_gear_set_serial.
    ok = (p.status.concat("") == "ok") if serials is not None or filters is not None else (p.status == "ok")
    stmt = (select(mv.name.label("version"), mv.model, mv.effects, mv.params_source, mv.created_at,
                   p.gear_set_serial, p.bench_run_id, p.yoke_rms_um, p.roll_rms_deg, p.force_rms_N, p.torque_rms_Nm)
            .join(p, (p.model_version_id == mv.id) & ok).order_by(mv.created_at, mv.id))
    if serials is not None:
        stmt = stmt.where(p.gear_set_serial.in_(list(serials)))
    if filters is not None:
        pop = Population.build()
        judged = pop.select_from(m.GearSet.serial, pinion=False).where(*filters.where(pop))
        stmt = stmt.where(p.gear_set_serial.in_(judged))
    columns = ["version", "model", "effects", "params_source", "created_at", "gear_set_serial", "bench_run_id",
               "yoke_rms_um", "roll_rms_deg", "force_rms_N", "torque_rms_Nm"]
    return pd.DataFrame(conn.execute(stmt).mappings().all(), columns=columns)


def stored_classes_of(conn: Connection, serials: Sequence[str]) -> dict[str, int | None]:
    """Serial -> the stored overall ISO 1328-1 class of the report each gear set was judged from
    (None: stored as unknown); gear sets without a stored class are left out."""
    if not has_quality(conn):
        return {}
    g, rq = m.GearSetQuality, m.RackQuality
    stmt = (select(g.gear_set_serial, rq.overall_class).join(rq, rq.cmm_report_id == g.cmm_report_id)
            .where(g.gear_set_serial.in_(list(serials))))
    return {serial: value for serial, value in conn.execute(stmt)}


# --- stored diagnoses (the diagnosis stage's tables, rackqc.pipeline.diagnose.run) ------------------

#: What a population of diagnoses may be grouped by: columns of ``diagnoses`` (NULL batch and lot: "(none)").
DIAGNOSIS_GROUPS = ("tested_on", "station", "batch", "pinion_lot")
DIAGNOSIS_COLUMNS = ("gear_set_serial", "model_version", "bench_run_id", "cmm_report_id", "station", "tested_on",
                     "batch", "pinion_lot", "status", "error", "n_missing", "n_unexplained", "report")


def _pinion_lot():
    """A diagnosis's pinion lot: its own (the stage copies the gear set's), else its gear set's (rows
    stored before the lot was), as the views of migration 0006 read it; the query joins ``gear_sets``."""
    return func.coalesce(m.Diagnosis.pinion_lot, m.GearSet.pinion_lot)


def has_diagnoses(conn: Connection) -> bool:
    """Whether the store has the diagnosis stage's tables (a store last migrated before 0004 has not)."""
    return inspect(conn).has_table(m.Diagnosis.__tablename__)


def stored_diagnoses(conn: Connection, serials: Sequence[str], model_version: str | None = None) -> pd.DataFrame:
    """The stored diagnoses of ``serials``: one row per gear set and baseline model version
    (``model_version`` only, if given), with :data:`DIAGNOSIS_COLUMNS`. ``report`` is
    :meth:`rackqc.pipeline.diagnose.Diagnosis.to_dict` data (``Diagnosis.from_json(report)`` rebuilds
    the diagnosis), None on an error row, whose ``error`` says why; ``missing`` lists the effects
    concluded missing, ``unexplained`` what no candidate explains."""
    d, mv = m.Diagnosis, m.ModelVersion
    if not has_diagnoses(conn) or not serials:
        return pd.DataFrame(columns=[*DIAGNOSIS_COLUMNS, "missing", "unexplained"])
    stmt = (select(d.gear_set_serial, mv.name.label("model_version"), d.bench_run_id, d.cmm_report_id, d.station,
                   d.tested_on, d.batch, _pinion_lot().label("pinion_lot"), d.status, d.error, d.n_missing, d.n_unexplained, d.report,
                   d.unexplained)
            .join(mv, mv.id == d.model_version_id).join(m.GearSet, m.GearSet.serial == d.gear_set_serial).where(d.gear_set_serial.in_(list(serials)))
            .order_by(d.gear_set_serial, mv.name))
    if model_version:
        stmt = stmt.where(mv.name == model_version)
    frame = pd.DataFrame([tuple(r) for r in conn.execute(stmt)], columns=[*DIAGNOSIS_COLUMNS, "unexplained"])
    frame["missing"] = [list(r["missing"]) if r else [] for r in frame["report"]]
    return frame


def effect_prevalence(conn: Connection, by: str | None, filters: Filters = Filters(),
                      model_version: str = "analytical") -> pd.DataFrame:
    """How often each effect was concluded missing against ``model_version``, per group ``by`` (one of
    :data:`DIAGNOSIS_GROUPS`, None: the whole selection), counted in SQL over the stored diagnoses of the
    gear sets ``filters`` select (bench day, station, batch of the diagnosed run and report).

    Columns: the group (``by``, or ``all``), ``effect``, ``n_diagnosed`` (gear sets diagnosed ok in
    the group), ``n_missing``, ``prevalence`` (n_missing / n_diagnosed); every effect concluded anywhere
    in the selection has a row in every group, 0 where none missed it. The same numbers as the
    ``effect_prevalence_by_*`` views of docs/queries.md, narrowed by the filters."""
    if by is not None and by not in DIAGNOSIS_GROUPS:
        raise ValueError(f"cannot group diagnoses by {by!r}; one of {', '.join(DIAGNOSIS_GROUPS)}")
    name = by or "all"
    columns = [name, "effect", "n_diagnosed", "n_missing", "prevalence"]
    if not has_diagnoses(conn):
        return pd.DataFrame(columns=columns)
    d, e, gs = m.Diagnosis, m.DiagnosisEffect, m.GearSet
    column = _pinion_lot() if by == "pinion_lot" else getattr(d, by) if by else None
    group = (func.coalesce(column, "(none)") if by in ("batch", "pinion_lot") else column) if by else literal("all")
    where = _diagnosis_where(filters, model_version)
    grouped = [group] if by else []
    diagnosed = pd.DataFrame(conn.execute(select(group.label(name), func.count().label("n_diagnosed"))
                                          .select_from(d).join(gs, gs.serial == d.gear_set_serial)
                                          .where(*where).group_by(*grouped)).all(),
                             columns=[name, "n_diagnosed"])
    found = pd.DataFrame(conn.execute(select(group.label(name), e.effect, func.count().label("n_missing"))
                                      .select_from(d).join(gs, gs.serial == d.gear_set_serial)
                                      .join(e, e.diagnosis_id == d.id).where(*where)
                                      .group_by(*grouped, e.effect)).all(), columns=[name, "effect", "n_missing"])
    if not by:
        diagnosed[name], found[name] = "all", "all"
    effects = pd.DataFrame({"effect": pd.Series(sorted(found["effect"].unique()), dtype=object)})
    out = diagnosed.merge(effects, how="cross").merge(found, on=[name, "effect"], how="left")
    out["n_missing"] = out["n_missing"].fillna(0).astype(int)
    out["prevalence"] = out["n_missing"] / out["n_diagnosed"]
    return out[columns].sort_values([name, "effect"], ignore_index=True)


def _diagnosis_where(filters: Filters, model_version: str) -> list:
    """The ok diagnoses against ``model_version`` of the gear sets ``filters`` select (bench day,
    station, batch, serial): each a column of ``diagnoses`` itself, so the night's rows come from
    ix_diagnoses_tested_on, never a scan of the year."""
    d, mv, f = m.Diagnosis, m.ModelVersion, filters
    where = [d.status == "ok", d.model_version_id == select(mv.id).where(mv.name == model_version).scalar_subquery()]
    where += [d.tested_on >= f.day_from] if f.day_from else []
    where += [d.tested_on <= f.day_to] if f.day_to else []
    where += [d.station == f.station] if f.station else []
    where += [d.batch == f.batch] if f.batch else []
    where += [d.gear_set_serial.icontains(f.serial_contains, autoescape=True)] if f.serial_contains else []
    return where


def stored_diagnosis(conn: Connection, serial: str, model_version: str = "analytical") -> dict | None:
    """The stored diagnosis of gear set ``serial`` against the baseline ``model_version``, with what
    says whether it is the one of today's inputs: the run, the prediction's ``prediction_hash``, the
    ``other_prediction_hash`` of the other baseline's ok prediction of the same run (None: there is
    none; rackqc.pipeline.diagnose.key.other_baseline), the CMM ``machine`` and the row's
    ``input_hash`` (rackqc.pipeline.diagnose.key.input_hash), and the model version's
    ``code_version``; None when none is stored (or the store has no such tables). One query."""
    from rackqc.pipeline.diagnose.key import other_baseline  # no numpy: the hash's own module

    if not has_diagnoses(conn):
        return None
    d, mv, p, r = m.Diagnosis, m.ModelVersion, m.Prediction, m.CmmReport
    other, other_version = aliased(m.Prediction), aliased(m.ModelVersion)
    stmt = (select(d.gear_set_serial, mv.name.label("model_version"), mv.code_version, d.bench_run_id,
                   d.cmm_report_id, r.machine, d.status, d.error, d.report, d.input_hash,
                   p.input_hash.label("prediction_hash"), other.input_hash.label("other_prediction_hash"),
                   d.computed_at)
            .join(mv, mv.id == d.model_version_id).join(p, p.id == d.prediction_id)
            .outerjoin(r, r.id == d.cmm_report_id)
            .outerjoin(other_version, other_version.name == (other_baseline(model_version) or ""))
            .outerjoin(other, (other.model_version_id == other_version.id) & (other.bench_run_id == d.bench_run_id)
                       & (other.status == "ok"))
            .where(d.gear_set_serial == serial, mv.name == model_version))
    row = conn.execute(stmt).first()
    return dict(row._mapping) if row is not None else None


def diagnosed_population(conn: Connection, filters: Filters, model_version: str = "analytical",
                         limit: int = 5000) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The stored diagnoses of a selection (a night, a station) as two small frames, for the
    population's groups and its physics warnings without reading any report's JSON:

    - one row per gear set: ``gear_set_serial``, ``station``, ``tested_on``, ``batch``,
      ``pinion_lot``, ``unexplained`` (the findings no candidate explains, [{channel, domain, ...}]),
      and the constant gain fitted per channel with its standard error (``yoke_gain``,
      ``yoke_gain_stderr``, ``roll_gain``, ``roll_gain_stderr``; NULL: not stored);
    - one row per effect concluded missing: ``gear_set_serial``, ``effect``, ``channels``
      ("yoke+roll"), ``params``, ``units``.

    At most ``limit`` gear sets (a night is 2,000), newest serial first."""
    d, e = m.Diagnosis, m.DiagnosisEffect
    where = _diagnosis_where(filters, model_version)
    columns = ["id", "gear_set_serial", "station", "tested_on", "batch", "pinion_lot", "unexplained",
               "yoke_gain", "yoke_gain_stderr", "roll_gain", "roll_gain_stderr"]
    sets = pd.DataFrame([tuple(r) for r in conn.execute(
        select(*(getattr(d, c) for c in columns))
        .where(*where).order_by(d.gear_set_serial.desc()).limit(int(limit)))] if has_diagnoses(conn) else [],
        columns=columns)
    found = pd.DataFrame([tuple(r) for r in conn.execute(
        select(e.diagnosis_id, e.effect, e.channels, e.params, e.units)
        .where(e.diagnosis_id.in_(sets["id"].tolist())))]
        if len(sets) else [], columns=["id", "effect", "channels", "params", "units"])
    found = found.merge(sets[["id", "gear_set_serial"]], on="id")
    return sets.drop(columns="id"), found[["gear_set_serial", "effect", "channels", "params", "units"]]


def missing_effects(conn: Connection, serials: Sequence[str], model_version: str = "analytical"
                    ) -> dict[str, list[str]]:
    """Serial -> the effects its stored diagnosis against ``model_version`` concluded missing (a page
    of the Overview's rows: one indexed lookup per serial); serials without a diagnosis are absent."""
    if not has_diagnoses(conn) or not serials:
        return {}
    d, e, mv = m.Diagnosis, m.DiagnosisEffect, m.ModelVersion
    stmt = (select(d.gear_set_serial, e.effect).join(e, e.diagnosis_id == d.id, isouter=True)
            .where(d.gear_set_serial.in_(list(serials)), d.status == "ok",
                   d.model_version_id == select(mv.id).where(mv.name == model_version).scalar_subquery())
            .order_by(d.gear_set_serial, e.effect))
    out: dict[str, list[str]] = {}
    for serial, effect in conn.execute(stmt):
        out.setdefault(serial, []).extend([effect] if effect else [])
    return out


def store_stamp(conn: Connection) -> tuple:
    """What changes whenever a stage writes: the largest id of the ingest log, bench runs,
    predictions, flags and diagnoses (each the end of its primary key's index, microseconds). An
    aggregate over the year (the totals, the trend, the error per model version) keyed by it is
    computed once per night's data, not once per visit."""
    tables = [m.IngestLog, m.BenchRun, m.Prediction, m.QualityFlag, m.Diagnosis]
    present = set(inspect(conn).get_table_names())
    return tuple(conn.execute(select(func.max(t.id))).scalar() if t.__tablename__ in present else None
                 for t in tables)
