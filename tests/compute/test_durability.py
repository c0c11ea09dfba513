"""What compute commits points only at durable files, and the series-writing stages clear killed writers' temp files."""

from __future__ import annotations

import math
import os
import time

from sqlalchemy import event, select
from sqlalchemy.orm import Session

from rackqc.db import models
from rackqc.db.series import STALE_AFTER_S, SeriesStore
from rackqc.pipeline.compute.run import BATCH


def test_no_prediction_row_commits_before_its_file_is_synced(inbox, store, monkeypatch):
    store.ingest(inbox)
    synced: set[str] = set()
    syncs = []
    sync = SeriesStore.sync

    def recording_sync(self):
        syncs.append(self.root)
        synced.update(str(p.relative_to(self.root)) for p in self.root.rglob("*.parquet"))
        sync(self)

    unsynced = []

    def check(session):
        session.flush()
        paths = session.scalars(select(models.Prediction.series_path).where(models.Prediction.series_path.is_not(None)))
        unsynced.extend(set(paths) - synced)

    monkeypatch.setattr(SeriesStore, "sync", recording_sync)
    event.listen(Session, "before_commit", check)
    try:
        summary = store.compute(workers=1)
    finally:
        event.remove(Session, "before_commit", check)

    assert summary.computed == {"analytical": 12} and summary.gear_sets == 6
    assert unsynced == []
    assert len(syncs) == math.ceil(6 / BATCH)              # one sync a batch of gear sets, not two fsyncs a file
    assert {row["series_path"] for row in store.rows().values()} <= synced


def _temp(folder, name: str, age_s: float):
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_bytes(b"PAR1 half a file")
    then = time.time() - age_s
    os.utime(path, (then, then))
    return path


def test_ingest_and_compute_remove_stale_temp_files_at_their_start(inbox, store):
    series = store.data / "series"
    run_folder, prediction_folder = series / "gear_set=GS26-00001", series / "predictions/model=analytical/gear_set=GS26-00001"
    stale_run = _temp(run_folder, ".rack_drive_x.k3j_9x2a.tmp", STALE_AFTER_S + 60)
    fresh_run = _temp(run_folder, ".rack_drive_y.k3j_9x2a.tmp", 1)
    stale_prediction = _temp(prediction_folder, ".rack_drive_x.p0q_1r2s.tmp", STALE_AFTER_S + 60)
    fresh_prediction = _temp(prediction_folder, ".rack_drive_y.p0q_1r2s.tmp", 1)

    store.ingest(inbox)
    assert not stale_run.exists() and fresh_run.exists()
    assert stale_prediction.exists()                          # ingest clears the bench runs' folders only

    assert store.compute().computed == {"analytical": 12}
    assert not stale_prediction.exists() and fresh_prediction.exists() and fresh_run.exists()
    rows = store.rows().values()
    assert all(store.series.exists(row["series_path"]) for row in rows)
