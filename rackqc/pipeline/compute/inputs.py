"""What a prediction depends on, and loading it from the store.

A bench run is predicted from its gear set's product design, its own measured
motion and the latest CMM report of its rack measured *before* the run started
(formats.md: a rack may be re-measured, every report is kept; a report made
after the bench test, e.g. an audit, is not what the gear set was built from).

The inputs are named by content, not by the store's ids, in the change-detection
hash: an id is only the order rows happened to be inserted in (a killed ingest
on PostgreSQL skips sequence numbers), so the same night would hash otherwise.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session, aliased

from rackqc.db import models
from rackqc.db.reports import geometry_values
from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry


@dataclass(frozen=True)
class RunInput:
    """One bench run and the CMM report it is predicted from (None: no report before the run yet)."""

    bench_run_id: int
    gear_set_serial: str
    rack_serial: str
    product_id: str
    test: str
    started_at: datetime
    series_path: str
    cmm_report_id: int | None
    bench_run_sha256: str            # of its bench file, which holds this run alone
    cmm_report_key: str | None       # report_key() of the report

    @property
    def run_key(self) -> str:
        """The run's file name in the series store, which its predictions reuse."""
        return Path(self.series_path).stem

    def describe(self) -> str:
        started = f"{self.started_at:%Y-%m-%d %H:%M:%S}"
        return f"gear set {self.gear_set_serial}, run {self.run_key} ({self.test} at {started})"


def plan_runs(session: Session, serials: list[str] | None = None) -> list[RunInput]:
    """Every bench run (of ``serials``, or all), each with the latest report of its rack before it."""
    BR, GS, CR, IL = models.BenchRun, models.GearSet, models.CmmReport, models.IngestLog
    # Ties in time go to the report ingested last: the CMM room sent a correction.
    latest = (select(CR.id).where(CR.rack_serial == GS.rack_serial, CR.measured_at < BR.started_at)
              .order_by(CR.measured_at.desc(), CR.id.desc()).limit(1).correlate(BR, GS).scalar_subquery())
    runs = (select(BR.id, BR.gear_set_serial, GS.rack_serial, GS.product_id, BR.test, BR.started_at,
                   BR.series_path, latest.label("cmm_report_id"), IL.sha256)
            .join(GS, GS.serial == BR.gear_set_serial).join(IL, IL.id == BR.ingest_id))
    if serials:
        runs = runs.where(BR.gear_set_serial.in_(serials))
    runs = runs.subquery()
    report_file = aliased(IL)
    query = (select(*runs.c, report_file.sha256, CR.rack_serial, CR.measured_at)
             .outerjoin(CR, CR.id == runs.c.cmm_report_id).outerjoin(report_file, report_file.id == CR.ingest_id)
             .order_by(runs.c.gear_set_serial, runs.c.started_at, runs.c.id))
    return [RunInput(*row[:9], None if row[7] is None else report_key(*row[9:])) for row in session.execute(query)]


def report_key(file_sha256: str, rack_serial: str, measured_at: datetime) -> str:
    """A CMM report by content: its file's sha256 and which of the file's reports it is (one per
    rack and measurement time, as ``cmm_reports`` is unique on them within a file)."""
    return f"{file_sha256}:{rack_serial}:{measured_at.isoformat()}"


def input_hash(run: RunInput, design: dict | None, version_config: dict, model_revision: dict) -> str:
    """sha256 of everything a prediction is a function of; reports and runs never change once stored,
    so their files' sha256 stand for them; the model's code by its revision (models.model_revision)."""
    payload = {"cmm_report": run.cmm_report_key, "bench_run": run.bench_run_sha256, "product": design,
               "model_version": version_config, "model": model_revision}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def load_report(session: Session, report_id: int, product: Product) -> tuple[models.CmmReport, RackGeometry]:
    """A CMM report's head and the rack geometry the models read from its values."""
    head = session.get(models.CmmReport, report_id)
    return head, RackGeometry.from_cmm(geometry_values(session, report_id), product)
