"""Shared by the tests: the plant's real example files and a look into a store."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import create_engine, func, select
from sqlalchemy.orm import Session

from rackqc.db import models

DATA = Path(__file__).resolve().parent / "data"
EXAMPLES = [p for d in ("products", "cmm", "bench") for p in sorted((DATA / d).iterdir())]


def row_counts(url: str) -> dict[str, int]:
    """Rows per table of the store at ``url``."""
    engine = create_engine(url)
    with Session(engine) as s:
        counts = {t.__tablename__: s.scalar(select(func.count()).select_from(t))
                  for t in (models.IngestLog, models.Product, models.Rack, models.CmmReport, models.CmmValue,
                            models.GearSet, models.BenchRun)}
    engine.dispose()
    return counts


def store_content(url: str) -> dict[str, set]:
    """Everything the store says, without surrogate keys, clock times or absolute paths."""
    engine = create_engine(url)
    with Session(engine) as s:
        content = {
            "log": set(s.execute(select(models.IngestLog.file_name, models.IngestLog.sha256,
                                        models.IngestLog.status)).all()),
            "products": set(s.scalars(select(models.Product.id))),
            "gear_sets": set(s.execute(select(models.GearSet.serial, models.GearSet.rack_serial,
                                              models.GearSet.pinion_serial)).all()),
            "cmm": set(s.execute(select(models.CmmReport.rack_serial, models.CmmReport.measured_at,
                                        models.CmmValue.key, models.CmmValue.value, models.CmmValue.attribute)
                                 .join(models.CmmValue)).all()),
            "runs": set(s.execute(select(models.BenchRun.gear_set_serial, models.BenchRun.test,
                                         models.BenchRun.started_at, models.BenchRun.n_samples,
                                         models.BenchRun.yoke_pp_um, models.BenchRun.series_path)).all()),
        }
        content["row_counts"] = {len(s.scalars(select(models.CmmValue.id)).all()),
                                 len(s.scalars(select(models.BenchRun.id)).all())}
    engine.dispose()
    return content
