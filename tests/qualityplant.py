"""A small generated plant through ``run_nightly``, once per database, for the stored-quality tests.

Its drawing has limits tight enough that some gear sets fail (the sample plant
passes everything at the drawing's own limits), one rack is measured but never
reaches the bench, and one rack's report lacks a pitch value, so every status
and both sources occur.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path

import pandas as pd
import pytest
from sqlalchemy import text

from rackqc.db.engine import make_engine
from rackqc.domain.product import read_product
from rackqc.pipeline.stages import run_nightly
from rackqc.sample_data.plant import generate_plant

from computeplant import PRODUCT_FILE, remeasurement, report_time

N_SETS, SEED = 8, 4
#: Its bench files are withheld: the rack is measured, the gear set never tested.
UNASSEMBLED = "GS26-00007"
#: Re-measured before its bench test without PITCH_05: its ISO class is unknown.
INCOMPLETE = "GS26-00003"
#: Near the middle of what this plant measures, so that the checks both pass and fail.
LIMITS = {"yoke_clearance_max_um = 100.0": "yoke_clearance_max_um = 19.0",
          "roll_pp_max_deg = 0.12": "roll_pp_max_deg = 0.068"}
TABLES = ("rack_quality", "gear_set_quality", "quality_flags", "cmm_reports", "cmm_values", "gear_sets",
          "bench_runs", "predictions", "model_versions")


@dataclass
class QualityStore:
    data: Path
    db: str
    truth: dict

    def frame(self, sql: str, params: dict | None = None) -> pd.DataFrame:
        engine = make_engine(self.db)
        try:
            with engine.begin() as conn:   # an UPDATE from a test commits; a SELECT answers a frame
                result = conn.execute(text(sql), params or {})
                return pd.DataFrame(result.all(), columns=list(result.keys())) if result.returns_rows else None
        finally:
            engine.dispose()

    def table(self, name: str) -> pd.DataFrame:
        return self.frame(f"SELECT * FROM {name}")


def build_plant(out: Path) -> dict:
    truth = generate_plant(out, N_SETS, SEED)
    inbox = out / "inbox"
    product_file = inbox / PRODUCT_FILE
    drawing = product_file.read_text(encoding="utf-8")
    for old, new in LIMITS.items():
        assert old in drawing
        drawing = drawing.replace(old, new)
    product_file.write_text(drawing, encoding="utf-8")
    for run in truth["gear_sets"][UNASSEMBLED]["runs"]:
        (inbox / run["file"]).unlink()
    product = read_product(product_file)
    remeasurement(out, truth, product, INCOMPLETE, inbox / "cmm" / "remeasured.dfq",
                  report_time(truth, INCOMPLETE) + timedelta(minutes=5), drop=("PITCH_05",))
    return truth


@pytest.fixture(scope="session", params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def quality_store(request, tmp_path_factory):
    """The plant after ``run_nightly``; tests may rerun stages but must leave it as they found it."""
    from conftest import _fresh_pg_database  # tests/conftest.py: a database of its own, dropped after

    out = tmp_path_factory.mktemp(f"quality_plant_{request.param}")
    truth = build_plant(out)
    urls = _fresh_pg_database() if request.param == "postgres" else _one(f"sqlite:///{out / 'rackqc.sqlite'}")
    url = next(urls)
    run_nightly(out / "inbox", out / "data", url, model="analytical")
    (out / "truth.json").write_text(json.dumps(truth), encoding="utf-8")
    yield QualityStore(out / "data", url, truth)
    urls.close()


def _one(url: str):
    yield url
