"""Stores for the dashboard tests: a small generated plant with a hidden pinion runout, ingested."""

from __future__ import annotations

import shutil
from pathlib import Path

N_SETS = 8
HIDDEN = ("pinion_runout",)
SEED = 7


def ingest_copy(inbox: Path, data: Path, db: str | None = None, nightly: bool = False) -> Path:
    """Ingest a copy of ``inbox`` (ingestion moves its files away) into the store at ``data`` and ``db``."""
    from rackqc.pipeline.stages import run_ingest, run_nightly

    copy = data / "inbox"
    shutil.copytree(inbox, copy)
    run_nightly(copy, data, db, model="analytical") if nightly else run_ingest(copy, data, db)
    return data
