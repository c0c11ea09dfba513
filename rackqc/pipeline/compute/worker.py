"""One gear set's predictions, in whichever process computes them.

A worker reads the store and writes prediction files, and returns the SQL rows
for the main process to write: SQLite has one writer, and one writer keeps the
batch's transactions simple on PostgreSQL too. The files are not durable yet:
the main process syncs the series store once per batch of gear sets before it
commits their rows (rackqc.pipeline.compute.run). Every failure that belongs to a
gear set becomes an error row naming it; none stops the batch.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from datetime import datetime
from functools import lru_cache

import numpy as np
import pandas as pd
from sqlalchemy.orm import Session, sessionmaker

from rackqc.db.engine import read_only_engine, session_factory
from rackqc.db.series import PREDICTIONS_DIR, SeriesStore
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product, StoredDesignInvalid, stored_product
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.compute.inputs import RunInput, load_report
from rackqc.pipeline.compute.models import Predictor, predictor
from rackqc.pipeline.compute.predict import (
    RMS_COLUMNS,
    PredictionFailed,
    describe_missing,
    empty_summary,
    missing_spaces_in_stroke,
    predicted_channels,
    prediction_frame,
    summary_columns,
)

#: Folder of the series store that holds predictions: predictions/model=<version>/gear_set=<serial>/.


@dataclass(frozen=True)
class Job:
    """One run to predict with one model version; ``input_hash`` is what the row will record."""

    run: RunInput
    version_id: int
    version: str
    model: str
    input_hash: str
    effects: tuple[str, ...] = ()      # fitted per run, scored out of sample (rackqc.pipeline.compute.effects)


@dataclass(frozen=True)
class GearSetTask:
    serial: str
    product_id: str
    design: dict | None            # None: the store has no design file for the product
    jobs: tuple[Job, ...]


@dataclass
class _Loaded:
    """What a gear set's jobs share: read once, whatever the number of runs and models."""

    session: Session
    series: SeriesStore
    product: Product
    samples: dict[str, pd.DataFrame] = field(default_factory=dict)
    reports: dict[int, tuple] = field(default_factory=dict)
    predictors: dict[str, Predictor] = field(default_factory=dict)

    def run_samples(self, run: RunInput) -> pd.DataFrame:
        if run.series_path not in self.samples:
            self.samples[run.series_path] = self.series.read_run(run.series_path)
        return self.samples[run.series_path]

    def report(self, report_id: int) -> tuple:
        if report_id not in self.reports:
            self.reports[report_id] = load_report(self.session, report_id, self.product)
        return self.reports[report_id]

    def predictor(self, model: str) -> Predictor:
        if model not in self.predictors:
            self.predictors[model] = predictor(model, self.product)
        return self.predictors[model]


def compute_gear_set(task: GearSetTask, sessions: sessionmaker[Session], series: SeriesStore) -> list[dict]:
    """The predictions rows (rackqc.db.models.Prediction columns) of every job of the task."""
    try:
        product = _product(task)
    except PredictionFailed as exc:
        return [_error_row(job, f"{job.run.describe()}, model {job.version}: {exc}") for job in task.jobs]
    with sessions() as session:
        loaded = _Loaded(session, series, product)
        return [_timed(job, loaded) for job in task.jobs]


#: A row's key, not a column: the CPU seconds of its job in the worker (read, predict, write its
#: file), which the writer adds up per model (ComputeSummary.cpu_s) and takes out of the row.
CPU_KEY = "cpu_s"


def _timed(job: Job, loaded: _Loaded) -> dict:
    start = time.process_time()
    row = _compute_job(job, loaded)
    return row | {CPU_KEY: time.process_time() - start}


def _product(task: GearSetTask) -> Product:
    try:
        return stored_product(task.product_id, task.design)
    except StoredDesignInvalid as exc:
        raise PredictionFailed(str(exc)) from exc


def _compute_job(job: Job, loaded: _Loaded) -> dict:
    run = job.run
    try:
        samples = loaded.run_samples(run)
        head, rack = loaded.report(run.cmm_report_id)
        kin = Kinematics.of_samples(samples)
        _require_spaces(head, rack, loaded.product, kin.rack_position_mm)
        prediction = loaded.predictor(job.model)(rack, kin, run.test)
        if job.effects:
            from rackqc.pipeline.compute.effects import add_effects

            prediction = add_effects(samples, kin, run.test, run.gear_set_serial, loaded.product, rack, prediction,
                                     job.effects)
        frame = _checked_frame(samples, prediction, head, rack)
    except PredictionFailed as exc:
        return _error_row(job, f"{run.describe()}, model {job.version}: {exc}")
    except Exception as exc:  # noqa: BLE001 - a model's own failure is that gear set's error, not the batch's
        first = (str(exc).strip().splitlines() or [""])[0]
        return _error_row(job, f"{run.describe()}, model {job.version}: internal error {type(exc).__name__}: {first}")
    prefix = f"{PREDICTIONS_DIR}/model={job.version}"
    # Not durable here: two fsyncs a file were 37 % of a worker's time; the batch's one sync replaces them.
    path = SeriesStore(loaded.series.root / prefix).write_run(run.gear_set_serial, run.run_key, frame, durable=False)
    columns = summary_columns(samples, frame)
    if job.effects:  # the model error of a version with fitted effects is the out-of-sample one
        columns |= {RMS_COLUMNS[c]: v for c, v in prediction.oos_rms.items() if columns.get(RMS_COLUMNS[c]) is not None}
    return _row(job, "ok", None, f"{prefix}/{path}", columns)


def _require_spaces(head, rack: RackGeometry, product: Product, rack_position_mm) -> None:
    missing = missing_spaces_in_stroke(rack, product, rack_position_mm)
    if missing:
        raise PredictionFailed(f"{_lacks(head, rack, missing)}, which the stroke "
                               f"{np.nanmin(rack_position_mm):.1f}..{np.nanmax(rack_position_mm):.1f} mm needs")


def _checked_frame(samples: pd.DataFrame, prediction, head, rack: RackGeometry) -> pd.DataFrame:
    try:
        return prediction_frame(samples, prediction, predicted_channels(samples))
    except PredictionFailed as exc:
        # A space outside the stroke can still spoil a model (a missing POS unorders the positions).
        missing = rack.missing_spaces()
        raise PredictionFailed(f"{exc}; {_lacks(head, rack, missing)}" if missing else str(exc)) from exc


def _lacks(head, rack: RackGeometry, spaces: list[int]) -> str:
    return (f"CMM report {head.id} of rack {head.rack_serial} ({head.source_file}, measured "
            f"{head.measured_at:%Y-%m-%d %H:%M:%S}) has no usable value for tooth space "
            f"{describe_missing(rack, spaces)}")


def _error_row(job: Job, message: str) -> dict:
    return _row(job, "error", message, None, {})


def _row(job: Job, status: str, error: str | None, series_path: str | None, columns: dict) -> dict:
    return {"model_version_id": job.version_id, "bench_run_id": job.run.bench_run_id,
            "gear_set_serial": job.run.gear_set_serial, "cmm_report_id": job.run.cmm_report_id,
            "status": status, "error": error, "input_hash": job.input_hash, "series_path": series_path,
            "computed_at": datetime.now(), **empty_summary(), **columns}


# --- worker processes (a pool here or a Dask cluster) --------------------------------------

@lru_cache(maxsize=4)
def _read_only(db_url: str, series_root: str) -> tuple[sessionmaker[Session], SeriesStore]:
    """The store as a worker process reads it: opened once (connections never cross processes),
    read-only, since this process never writes a row."""
    return session_factory(read_only_engine(db_url)), SeriesStore(series_root)


def compute_on_worker(task: GearSetTask, store: tuple[str, str], sync_here: bool = False) -> list[dict]:
    """:func:`compute_gear_set` in a worker process; ``store`` is (database URL, series root).

    ``sync_here``: the worker may be on another machine, whose page cache the main process's
    sync cannot reach, so it makes the gear set's files durable itself before returning their rows.
    """
    sessions, series = _read_only(*store)
    rows = compute_gear_set(task, sessions, series)
    if sync_here:
        series.sync()
    return rows
