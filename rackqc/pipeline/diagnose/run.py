"""The diagnosis stage: every gear set's latest rack-drive run diagnosed against each stored baseline.

Incremental, as compute and quality are: a diagnosis row records the sha256 of
its inputs, which is the baseline prediction's own input hash (CMM report,
bench run, product design, model version and code), the other baseline's
prediction of the same run, the diagnosis rules and the effects registered; a
gear set whose hash is the stored one is not diagnosed again. The baselines are
the model versions without effects (``analytical``, ``multibody``) with an ok
stored prediction of the run: the stage never runs a model, it reads the
compute stage's prediction files. When both are stored, each one's diagnosis
gets the other's prediction, whose difference from its own competes as a
model-form term (:class:`~rackqc.pipeline.diagnose.model_form.ModelDifference`);
so a change of either prediction makes both diagnoses of the gear set due.

Gear sets go to worker processes from :data:`POOL_FROM` of them
(:mod:`rackqc.pipeline.parallel`), which read the store read-only and return
rows; this process writes every row, one transaction per gear set (its
diagnoses of every baseline and the effects they conclude missing), so a kill
or a full disk leaves each gear set with its old diagnoses or its new ones,
never half. No file is written: the diagnoses live in SQL alone.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from functools import lru_cache

import numpy as np
import pandas as pd
from sqlalchemy import Connection, Engine, delete, insert, select

from rackqc.config import cmm_uncertainty_of
from rackqc.db import models as m
from rackqc.db.engine import read_only_engine, session_factory
from rackqc.db.reports import geometry_values
from rackqc.db.series import SeriesStore
from rackqc.domain.channels import CHANNELS, PREDICTED, RECORDED, BenchTest
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product, StoredDesignInvalid, stored_product
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.diagnose.diagnosis import diagnose
from rackqc.pipeline.diagnose.key import (  # noqa: F401 (RULES_VERSION: the stage's)
    RULES_VERSION,
    effects_fingerprint,
    input_hash,
    other_baseline,
)
from rackqc.pipeline.diagnose.rundata import RunData, measured_channels, stored_run_data
from rackqc.pipeline.parallel import executor, worker_count

#: The run diagnosed: the rack drive has both strokes and every pinion angle (docs/diagnosis.md).
TEST = BenchTest.RACK_DRIVE.value
#: Gear sets from which ``workers=None`` starts a process pool: a worker's start and imports
#: (~2 s) against ~0.2 s of diagnosis a gear set and baseline.
POOL_FROM = 40
#: Ids per IN (...) list: far below SQLite's and PostgreSQL's limits on bound parameters.
IN_CHUNK = 500


def channel_columns() -> dict[str, tuple[str, str]]:
    """Short channel name -> its (RMS, noise floor) columns of ``diagnoses``: the channels the
    rack drive records and a model predicts, named ``<short>_rms_<unit>`` (yoke_rms_um)."""
    return {CHANNELS[n].short: (f"{CHANNELS[n].short}_rms_{CHANNELS[n].unit.lower()}",
                                f"{CHANNELS[n].short}_floor_{CHANNELS[n].unit.lower()}")
            for n in RECORDED[BenchTest.RACK_DRIVE] if n in PREDICTED}


@dataclass
class DiagnoseSummary:
    diagnosed: Counter = field(default_factory=Counter)     # baseline version -> gear sets diagnosed now
    errors: list[str] = field(default_factory=list)          # messages of the error rows written now
    unchanged: int = 0                                       # (gear set, baseline) pairs whose inputs did not change
    waiting: list[str] = field(default_factory=list)         # gear sets with no ok stored baseline of the run
    removed: int = 0                                         # stale diagnoses removed (their baseline is gone)
    gear_sets: int = 0                                       # gear sets diagnosed now


@dataclass(frozen=True)
class Job:
    """One gear set's latest rack-drive run against one stored baseline prediction."""

    bench_run_id: int
    series_path: str
    station: str
    operator: str
    started_at: datetime
    model_version_id: int
    version: str
    prediction_id: int
    prediction_path: str
    cmm_report_id: int | None
    batch: str | None
    input_hash: str
    cmm_uncertainty: dict[str, float] = field(default_factory=dict)   # U (k = 2) of the report's CMM
    other_version: str | None = None            # the other baseline with an ok prediction of the run
    other_prediction_path: str | None = None    # its prediction file (None: the store has none)


@dataclass(frozen=True)
class GearSetTask:
    serial: str
    rack_serial: str
    product_id: str
    design: dict | None            # None: the store has no design file for the product
    jobs: tuple[Job, ...]
    pinion_lot: str | None = None  # as the bench log named it (NULL: none did)


def diagnose_stage(engine: Engine, series: SeriesStore, serials: Sequence[str] | None = None,
                   workers: int | None = None, on_plan: Callable[[int], None] | None = None,
                   on_gear_set: Callable[[str], None] | None = None,
                   cmm_uncertainty: dict | None = None, dask: str | None = None) -> DiagnoseSummary:
    """Diagnose every gear set (of ``serials``, or all) whose baseline inputs changed, and store it.
    ``cmm_uncertainty``: the ``[cmm_uncertainty]`` table of the configuration (per CMM machine);
    ``dask``: a Dask scheduler's address or "local" to diagnose on (raises ClusterUnavailable)."""
    summary = DiagnoseSummary()
    with engine.connect() as conn:
        tasks, stale = plan(conn, serials, summary, cmm_uncertainty or {})
    if stale:
        with session_factory(engine).begin() as session:
            session.execute(delete(m.Diagnosis).where(m.Diagnosis.id.in_(stale)))
        summary.removed = len(stale)
    if on_plan:
        on_plan(len(tasks))
    workers = worker_count(workers, len(tasks), POOL_FROM, dask)
    for serial, rows in _results(tasks, engine, series, workers, dask):
        _write(engine, serial, rows)
        summary.gear_sets += 1
        for row, _effects in rows:
            if row["status"] == "ok":
                summary.diagnosed[row["version"]] += 1
            else:
                summary.errors.append(row["error"])
        if on_gear_set:
            on_gear_set(serial)
    return summary


# --- what is due -----------------------------------------------------------------------------

def plan(conn: Connection, serials: Sequence[str] | None, summary: DiagnoseSummary, uncertainty_table: dict
         ) -> tuple[list[GearSetTask], list[int]]:
    """The gear sets to diagnose now, and the ids of stored diagnoses no current baseline backs."""
    BR, GS = m.BenchRun, m.GearSet
    runs = (select(BR.id, BR.gear_set_serial, BR.station, BR.operator, BR.started_at, BR.series_path,
                   GS.rack_serial, GS.product_id, GS.pinion_lot)
            .join(GS, GS.serial == BR.gear_set_serial).where(BR.test == TEST))
    if serials:
        runs = runs.where(BR.gear_set_serial.in_(list(serials)))
    latest = _frame(conn, runs).sort_values(["started_at", "id"]).groupby("gear_set_serial").tail(1)
    baselines = {row.id: row.name for row in conn.execute(select(m.ModelVersion.id, m.ModelVersion.name,
                                                                 m.ModelVersion.model, m.ModelVersion.effects))
                 if not row.effects and row.name == row.model}
    P = m.Prediction
    predictions = pd.concat([_frame(conn, select(P.id, P.model_version_id, P.bench_run_id, P.cmm_report_id, P.status,
                                                 P.input_hash, P.series_path)
                                    .where(P.bench_run_id.in_(ids), P.model_version_id.in_(list(baselines))))
                             for ids in _id_chunks(latest["id"])] or [_empty()], ignore_index=True)
    report_ids = sorted({int(r) for r in predictions["cmm_report_id"].dropna()})
    reports = {rid: (batch, machine) for ids in _id_chunks(report_ids) for rid, batch, machine in
               conn.execute(select(m.CmmReport.id, m.CmmReport.batch, m.CmmReport.machine)
                            .where(m.CmmReport.id.in_(ids)))}
    D = m.Diagnosis
    stored_query = select(D.id, D.gear_set_serial, D.model_version_id, D.input_hash)
    if serials:
        stored_query = stored_query.where(D.gear_set_serial.in_(list(serials)))
    stored = {(s, v): (i, h) for i, s, v, h in conn.execute(stored_query)}
    designs = dict(conn.execute(select(m.Product.id, m.Product.design)).all())
    fingerprint = effects_fingerprint()

    by_run = {run_id: mine for run_id, mine in predictions.groupby("bench_run_id")}
    tasks, backed = [], set()
    for run in latest.itertuples(index=False):
        mine = by_run.get(run.id)
        ok = mine[mine["status"] == "ok"] if mine is not None else None
        if ok is None or ok.empty:
            summary.waiting.append(f"gear set {run.gear_set_serial}: its latest {TEST.replace('_', ' ')} run has no "
                                   "ok stored baseline prediction yet (rackqc compute first)")
            continue
        jobs = []
        by_version = {baselines[int(p.model_version_id)]: p for p in ok.itertuples(index=False)}
        for p in ok.itertuples(index=False):
            report = None if pd.isna(p.cmm_report_id) else int(p.cmm_report_id)
            batch, machine = reports.get(report, (None, None))
            uncertainty = cmm_uncertainty_of(uncertainty_table, machine)
            version = baselines[int(p.model_version_id)]
            other_version = other_baseline(version)
            other = by_version.get(other_version)
            digest = input_hash(p.input_hash, fingerprint, uncertainty, None if other is None else other.input_hash)
            key = (run.gear_set_serial, int(p.model_version_id))
            backed.add(key)
            if stored.get(key, (None, None))[1] == digest:
                summary.unchanged += 1
                continue
            jobs.append(Job(int(run.id), run.series_path, run.station, run.operator, run.started_at.to_pydatetime(),
                            int(p.model_version_id), version, int(p.id), p.series_path, report, batch, digest,
                            uncertainty, None if other is None else other_version,
                            None if other is None else other.series_path))
        if jobs:
            tasks.append(GearSetTask(run.gear_set_serial, run.rack_serial, run.product_id,
                                     designs.get(run.product_id), tuple(jobs),
                                     None if pd.isna(run.pinion_lot) else run.pinion_lot))
    stale = [i for key, (i, _h) in stored.items() if key not in backed]
    return tasks, stale


def _frame(conn: Connection, stmt) -> pd.DataFrame:
    result = conn.execute(stmt)
    return pd.DataFrame([tuple(r) for r in result], columns=list(result.keys()))


def _empty() -> pd.DataFrame:
    return pd.DataFrame(columns=["id", "model_version_id", "bench_run_id", "cmm_report_id", "status", "input_hash",
                                 "series_path"])


def _id_chunks(ids) -> Iterator[list[int]]:
    ids = [int(i) for i in ids]
    for start in range(0, len(ids), IN_CHUNK):
        yield ids[start:start + IN_CHUNK]


# --- one gear set, in whichever process -------------------------------------------------------

def diagnose_gear_set(task: GearSetTask, conn: Connection, series: SeriesStore
                      ) -> tuple[str, list[tuple[dict, list[dict]]]]:
    """(serial, [(diagnoses row, its diagnosis_effects rows)] of each job); a failure of one gear
    set becomes its error rows, naming it and the run, and never stops the batch."""
    out = []
    try:
        product = stored_product(task.product_id, task.design)
    except StoredDesignInvalid as exc:
        return task.serial, [(_row(task, job, "error", f"{_where(task, job)}: {exc}"), []) for job in task.jobs]
    racks: dict[int | None, RackGeometry] = {}
    samples = {}
    predictions: dict[str, dict[str, np.ndarray]] = {}    # each prediction file read once a gear set

    def prediction(path: str) -> dict[str, np.ndarray]:
        if path not in predictions:
            predictions[path] = baseline_channels(series.read_run(path))
        return predictions[path]

    for job in task.jobs:
        try:
            if job.cmm_report_id not in racks:
                racks[job.cmm_report_id] = _rack(conn, job.cmm_report_id, product)
            if job.series_path not in samples:
                samples[job.series_path] = series.read_run(job.series_path)
            run = job_run_data(task, job, samples[job.series_path])
            other = None if job.other_prediction_path is None else prediction(job.other_prediction_path)
            report = diagnose(run, product, racks[job.cmm_report_id], prediction(job.prediction_path),
                              model=job.version, cmm_uncertainty=job.cmm_uncertainty or None,
                              other_prediction=other, other_model=job.other_version or "").to_dict()
        except Exception as exc:  # noqa: BLE001 - the method's own failure is that gear set's error row
            first = (str(exc).strip().splitlines() or [""])[0]
            out.append((_row(task, job, "error", f"{_where(task, job)}: {type(exc).__name__}: {first}"), []))
            continue
        out.append(diagnosis_rows(task, job, report))
    return task.serial, out


def job_run_data(task: GearSetTask, job: Job, samples: pd.DataFrame) -> RunData:
    """The diagnosis input of the job's stored run (the read side builds it the same way)."""
    return stored_run_data(task.serial, TEST, Kinematics.of_samples(samples), measured_channels(samples),
                           job.station, job.operator, job.started_at, job.batch, task.rack_serial)


def baseline_channels(frame: pd.DataFrame) -> dict[str, np.ndarray]:
    """A stored prediction's channels as the model gave them: the effects are fitted against the
    model's own prediction, the files' zeros are nuisance offsets of the fit (docs/diagnosis.md)."""
    return {c: frame[c].to_numpy(float) for c in PREDICTED if c in frame}


def diagnosis_rows(task: GearSetTask, job: Job, report: dict) -> tuple[dict, list[dict]]:
    """The ``diagnoses`` row of a report (:meth:`Diagnosis.to_dict`) and its ``diagnosis_effects`` rows."""
    row = _row(task, job, "ok", None)
    for short, (rms_column, floor_column) in channel_columns().items():
        channel = report["channels"].get(short, {})
        row[rms_column], row[floor_column] = channel.get("rms_residual"), channel.get("noise_floor")
    for short, (gain_column, stderr_column) in m.DIAGNOSIS_GAIN_COLUMNS.items():
        gain = report.get("gains", {}).get(short, {})
        row[gain_column], row[stderr_column] = gain.get("g"), gain.get("stderr")
    unexplained = [{k: u[k] for k in ("channel", "domain", "description", "fraction_of_residual")}
                   for u in report["unexplained"]]
    row |= {"n_missing": len(report["missing"]), "n_unexplained": len(unexplained), "unexplained": unexplained,
            "report": report}
    effects = [{"effect": c["effect"], "channels": c["channel"], "explained_fraction": c["explained_fraction"],
                "delta_bic": c["criterion"], "params": c["params"], "units": c.get("units", {})}
               for c in report["candidates"] if c["effect"] in report["missing"]]
    return row, effects


def _row(task: GearSetTask, job: Job, status: str, error: str | None) -> dict:
    return {"gear_set_serial": task.serial, "bench_run_id": job.bench_run_id, "model_version_id": job.model_version_id,
            "version": job.version, "prediction_id": job.prediction_id, "cmm_report_id": job.cmm_report_id,
            "station": job.station, "tested_on": job.started_at.date(), "batch": job.batch,
            "pinion_lot": task.pinion_lot,
            "status": status, "error": error, "n_missing": 0, "n_unexplained": 0, "unexplained": [], "report": None,
            "input_hash": job.input_hash, "computed_at": datetime.now(),
            **{column: None for pair in channel_columns().values() for column in pair},
            **{column: None for pair in m.DIAGNOSIS_GAIN_COLUMNS.values() for column in pair}}


def _where(task: GearSetTask, job: Job) -> str:
    return (f"gear set {task.serial}, {TEST.replace('_', ' ')} run at {job.started_at:%Y-%m-%d %H:%M:%S}, "
            f"baseline {job.version}")


def _rack(conn: Connection, report_id: int | None, product: Product) -> RackGeometry:
    if report_id is None:
        raise ValueError("the baseline names no CMM report")
    return RackGeometry.from_cmm(geometry_values(conn, report_id), product)


# --- where the gear sets are diagnosed, and the one writer -------------------------------------

def _results(tasks: list[GearSetTask], engine: Engine, series: SeriesStore, workers: int, dask: str | None
             ) -> Iterator[tuple[str, list]]:
    if not tasks:
        return
    if dask is None and (workers <= 1 or len(tasks) <= 1):
        with engine.connect() as conn:
            for task in tasks:
                yield diagnose_gear_set(task, conn, series)
        return
    store = (engine.url.render_as_string(hide_password=False), str(series.root))
    with executor(min(workers, len(tasks)), dask, preload=["rackqc.pipeline.diagnose.run"]) as pool:
        yield from pool.unordered(diagnose_on_worker, tasks, store)


@lru_cache(maxsize=4)
def _read_only(db_url: str, series_root: str) -> tuple[Engine, SeriesStore]:
    """The store as a worker process reads it: opened once, read-only (it never writes a row)."""
    return read_only_engine(db_url), SeriesStore(series_root)


def diagnose_on_worker(task: GearSetTask, store: tuple[str, str]) -> tuple[str, list]:
    """:func:`diagnose_gear_set` in a worker process; ``store`` is (database URL, series root)."""
    engine, series = _read_only(*store)
    with engine.connect() as conn:
        return diagnose_gear_set(task, conn, series)


def _write(engine: Engine, serial: str, rows: list[tuple[dict, list[dict]]]) -> None:
    """Replace the gear set's diagnoses of these baselines, and their effects, in one transaction."""
    D = m.Diagnosis
    with session_factory(engine).begin() as session:
        session.execute(delete(D).where(D.gear_set_serial == serial,
                                        D.model_version_id.in_([row["model_version_id"] for row, _ in rows])))
        for row, effects in rows:
            values = {k: v for k, v in row.items() if k != "version"}
            diagnosis_id = session.execute(insert(D).values(**values).returning(D.id)).scalar_one()
            if effects:
                session.execute(insert(m.DiagnosisEffect), [e | {"diagnosis_id": diagnosis_id} for e in effects])

