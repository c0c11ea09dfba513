"""`rackqc nightly --no-diagnose`: the night without its diagnosis stage (benchmarks/bench_nightly.py
runs it so to show ingest, compute and quality linear at sizes whose diagnosis would not fit)."""

from __future__ import annotations

import sqlite3

from cli.conftest import rackqc

from rackqc.sample_data.plant import generate_plant


def _count(db, table: str) -> int:
    with sqlite3.connect(db) as conn:
        return conn.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]


def test_nightly_without_the_diagnosis_stage_runs_the_others_and_diagnoses_nothing(tmp_path):
    generate_plant(tmp_path / "plant", 2, 5)
    data = tmp_path / "data"
    ran = rackqc("nightly", str(tmp_path / "plant" / "inbox"), "--data", str(data), "--model", "analytical",
                 "--no-diagnose")
    assert ran.code == 0 and "Traceback" not in ran.err, ran.err
    stages = [line.split(":")[0] for line in ran.err.splitlines() if line[:1].isalpha()]
    assert {"ingest", "compute", "quality"} <= set(stages) and "diagnose" not in stages, ran.err
    db = data / "rackqc.sqlite"
    assert _count(db, "bench_runs") >= 4 and _count(db, "predictions") >= 4 and _count(db, "gear_set_quality") == 2
    assert _count(db, "diagnoses") == 0
    # The stage left is the next night's, or `rackqc diagnose`'s: the same store, diagnosed now.
    again = rackqc("nightly", str(tmp_path / "plant" / "inbox"), "--data", str(data), "--model", "analytical")
    assert again.code == 0 and "diagnose:" in again.err, again.err
    assert _count(db, "diagnoses") == 2
