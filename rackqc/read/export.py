"""Export one gear set: measured and predicted channels side by side, one file per bench run.

Each run is written twice, ``<serial>_<run_key>.csv`` and ``.parquet``, with
the columns ``time [s]``, ``rack_position [mm]``, ``direction``, then
``<source>_<channel> [unit]`` for source ``measured`` and every model version
with an ok prediction of the run (``analytical``, ``multibody``, ...), channel
``rack_roll``, ``yoke_position``, ``rack_force``, ``pinion_torque`` (those the
run has), units those of the store (``records.CHANNEL_UNITS``). Predictions
are made on the run's own samples, so the rows pair one to one.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from sqlalchemy import select
from sqlalchemy.orm import Session

from rackqc.db import models
from rackqc.db.series import SeriesStore
from rackqc.domain.channels import CHANNEL_UNITS, PREDICTED
from rackqc.pipeline.stages import open_store

MEASURED = "measured"
#: Exported channels, in the store's channel order.
EXPORTED = [c for c in CHANNEL_UNITS if c in PREDICTED]
MOTION = {"time": "time [s]", "rack_position": "rack_position [mm]", "direction": "direction"}


class UnknownGearSet(LookupError):
    """The serial names no gear set of the store."""


def column_name(source: str, channel: str) -> str:
    return f"{source}_{channel} [{CHANNEL_UNITS[channel]}]"


def export_gear_set(session: Session, series: SeriesStore, serial: str, out: Path) -> list[Path]:
    """Write the gear set's runs into ``out``; returns the files written (CSV and Parquet per run)."""
    if session.get(models.GearSet, serial) is None:
        known = session.scalars(select(models.GearSet.serial).order_by(models.GearSet.serial).limit(5)).all()
        raise UnknownGearSet(f"gear set {serial!r} is not in the store (known, e.g.: {', '.join(known) or 'none'})")
    runs = session.scalars(select(models.BenchRun).where(models.BenchRun.gear_set_serial == serial)
                           .order_by(models.BenchRun.started_at, models.BenchRun.id)).all()
    out.mkdir(parents=True, exist_ok=True)
    predicted = _predictions(session, serial)
    written = []
    for run in runs:
        table = run_table(series, run.series_path, predicted[run.id])
        stem = out / f"{serial}_{Path(run.series_path).stem}"
        table.to_csv(stem.with_suffix(".csv"), index=False)
        pq.write_table(pa.Table.from_pandas(table, preserve_index=False), stem.with_suffix(".parquet"))
        written += [stem.with_suffix(".csv"), stem.with_suffix(".parquet")]
    return written


def run_table(series: SeriesStore, measured_path: str, predictions: list[tuple[str, str]]) -> pd.DataFrame:
    """One run's export table from its measured file and (version name, prediction file) pairs."""
    measured = series.read_run(measured_path)
    columns = {label: measured[name].to_numpy() for name, label in MOTION.items()}
    for source, frame in [(MEASURED, measured), *((name, series.read_run(path)) for name, path in predictions)]:
        if len(frame) != len(measured):
            raise ValueError(f"{source} prediction of {measured_path} has {len(frame)} samples, "
                             f"the run {len(measured)}")
        columns |= {column_name(source, c): frame[c].to_numpy() for c in EXPORTED if c in frame}
    return pd.DataFrame(columns)


def _predictions(session: Session, serial: str) -> dict[int, list[tuple[str, str]]]:
    """Bench run id -> (version name, file) of its ok predictions, versions in the order they were made."""
    P, MV = models.Prediction, models.ModelVersion
    rows = session.execute(select(P.bench_run_id, MV.name, P.series_path).join(MV, MV.id == P.model_version_id)
                           .where(P.gear_set_serial == serial, P.status == "ok").order_by(MV.id))
    out = defaultdict(list)
    for run_id, name, path in rows:
        out[run_id].append((name, path))
    return out


def run_export(serial: str, out: Path, data: Path | None, db: str | None) -> list[Path]:
    """The ``rackqc export`` stage: :func:`export_gear_set` on the configured store."""
    _, engine, sessions, series = open_store(data, db)
    try:
        with sessions() as session:
            return export_gear_set(session, series, serial, Path(out))
    finally:
        engine.dispose()
