"""Quality stage speed: classes and flags of a night's gear sets against reading their runs alone.

    python benchmarks/bench_quality.py [--sets 2000]

Generates a plant, ingests it and runs compute (not timed), then times the
quality stage over every gear set (grade every CMM report, predict every rack on
the nominal cycle, judge every latest bench run, write the rows) against the
bare pyarrow read of the same runs' Parquet files, measured side by side in this
run: reading is the part the stage cannot avoid, and the limit is that
everything else costs at most as much again (ratio 2). Also times the rerun
with nothing changed, and prints the load average: on a shared machine the wall
time says as much about the neighbours as about the code.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
from sqlalchemy import select

from rackqc.db import models
from rackqc.db.engine import make_engine
from rackqc.db.series import SeriesStore
from rackqc.pipeline.quality.run import RUN_COLUMNS, run_quality
from rackqc.pipeline.stages import run_compute, run_ingest
from rackqc.sample_data.plant import generate_plant

LIMIT = 2.0


def bare_read_seconds(root: Path, paths: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of pyarrow reading the columns the flags need from every run, nothing else."""
    start, cpu = time.perf_counter(), time.process_time()
    for path in paths:
        file = pq.ParquetFile(root / path)
        file.read(columns=[c for c in RUN_COLUMNS if c in file.schema_arrow.names])
    return time.perf_counter() - start, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sets", type=int, default=2000)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="rackqc-bench-quality-"))
    try:
        generate_plant(work / "plant", n_sets=args.sets, seed=11, sets_per_day=args.sets)
        data, db = work / "data", f"sqlite:///{work / 'data' / 'rackqc.sqlite'}"
        run_ingest(work / "plant" / "inbox", data, db, settle_s=0)
        run_compute(data, db)
        engine, series = make_engine(db), SeriesStore(data / "series")
        with engine.connect() as conn:
            paths = list(conn.execute(select(models.BenchRun.series_path)).scalars())

        bare, bare_cpu = min(bare_read_seconds(series.root, paths) for _ in range(2))
        load = os.getloadavg()[0]
        start, cpu = time.perf_counter(), time.process_time()
        summary = run_quality(engine, series)
        stage, stage_cpu = time.perf_counter() - start, time.process_time() - cpu
        assert summary.gear_sets == args.sets, summary
        start = time.perf_counter()
        again = run_quality(engine, series)
        rerun = time.perf_counter() - start
        assert again.gear_sets == 0 and again.unchanged == args.sets, again
        engine.dispose()

        ratio = stage / bare
        print(f"{args.sets} gear sets, {summary.reports} CMM reports, {len(paths)} bench runs; "
              f"load average {load:.1f}")
        print(f"bare pyarrow read of the runs: {bare:.2f} s, CPU {bare_cpu:.2f} s ({bare * 1e3 / len(paths):.2f} ms "
              "per run)")
        print(f"quality stage:                 {stage:.2f} s, CPU {stage_cpu:.2f} s ({stage * 1e3 / args.sets:.2f} ms "
              f"per gear set), ratio {ratio:.2f} (limit {LIMIT:g}) -> {'PASS' if ratio <= LIMIT else 'FAIL'}")
        print(f"rerun, nothing changed:        {rerun:.2f} s")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
