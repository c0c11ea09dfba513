"""Ingest speed: bench logs against reading the same files with pyarrow / npTDMS alone.

    python benchmarks/bench_ingest.py [--sets 100] [--workers N] [--profile]

Generates a plant, ingests its product and CMM files, then times the
ingestion of its bench logs (read, check, Parquet, SQL, archive) against the
bare library reads of the same files, measured side by side in this run. The
limit (issue 15) is a ratio of 1.5. Also prints DFQ racks per second, and
the CPU time beside the wall time, of this process (the single database writer)
and of the reader processes (sampled, less what the forkserver had spent before the
timed run): on a shared machine the wall time says
as much about the neighbours as about the code, the CPU times do not. With
``--workers 1`` this process does all of the work. ``--profile`` runs the timed
ingestion under cProfile on the CPU clock and prints where the time went (with
``--workers 1``, so that the readers run in this process).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import tempfile
import threading
import time
from pathlib import Path

import psutil
import pyarrow.csv as pacsv
from nptdms import TdmsFile

from rackqc.pipeline.ingest.dfq import read_dfq
from rackqc.pipeline.stages import run_ingest
from rackqc.sample_data.plant import generate_plant

from bench_nightly import sample_tree

LIMIT = 1.5


def bare_read_seconds(files: list[Path]) -> tuple[float, float]:
    """Wall and CPU seconds of pyarrow's CSV reader (past the '#' header) and npTDMS, nothing else."""
    start, cpu = time.perf_counter(), time.process_time()
    for path in files:
        if path.suffix == ".tdms":
            TdmsFile.read(path)
        else:
            with open(path, "rb") as fh:
                header = sum(1 for line in fh if line.startswith(b"#"))
            pacsv.read_csv(path, read_options=pacsv.ReadOptions(skip_rows=header))
    return time.perf_counter() - start, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sets", type=int, default=100)
    parser.add_argument("--workers", type=int, default=None, help="ingest worker processes (default: one per core)")
    parser.add_argument("--profile", action="store_true", help="cProfile the timed ingestion (CPU clock)")
    args = parser.parse_args()
    profile = cProfile.Profile(time.process_time) if args.profile else None
    work = Path(tempfile.mkdtemp(prefix="rackqc-bench-ingest-"))
    try:
        generate_plant(work / "plant", n_sets=args.sets, seed=7)
        inbox = work / "plant" / "inbox"
        bench = inbox / "bench"
        staged = work / "bench"
        shutil.move(str(bench), str(staged))
        files = sorted(p for p in staged.rglob("*") if p.is_file())
        data, db = work / "data", f"sqlite:///{work / 'data' / 'rackqc.sqlite'}"

        dfq = sorted(inbox.rglob("*.dfq"))
        start = time.perf_counter()
        racks = sum(read_dfq(p).values["rack_serial"].nunique() for p in dfq)
        dfq_rate = racks / (time.perf_counter() - start)
        run_ingest(inbox, data, db, settle_s=0)          # products and CMM: not timed

        bare, bare_cpu = min(bare_read_seconds(files) for _ in range(3))
        shutil.copytree(staged, bench)
        load = os.getloadavg()[0]
        me = psutil.Process()
        workers_cpu: dict[int, float] = {}
        done = threading.Event()

        def watch() -> None:          # the reader processes' CPU, sampled: they end before we could ask
            while not done.wait(0.05):
                for child in me.children():
                    sample_tree(child, workers_cpu)

        # The forkserver, started by the untimed ingest above, is alive already and has spent its
        # imports' CPU (1-2 s): only what each process spends from here on is the timed run's.
        before: dict[int, float] = {}
        for child in me.children():
            sample_tree(child, before)
        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        start, cpu = time.perf_counter(), time.process_time()
        if profile:
            profile.enable()
        summary = run_ingest(inbox, data, db, workers=args.workers, settle_s=0)
        if profile:
            profile.disable()
        ingest, ingest_cpu = time.perf_counter() - start, time.process_time() - cpu
        done.set()
        watcher.join()
        readers_cpu = sum(seconds - before.get(pid, 0.0) for pid, seconds in workers_cpu.items())
        assert summary.counts["ingested"] == len(files), summary.counts

        ratio = ingest / bare
        n = len(files)
        print(f"bench logs: {n} files, {sum(p.stat().st_size for p in files) / 1e6:.1f} MB; load average {load:.1f}")
        print(f"bare pyarrow/npTDMS read: {bare * 1e3 / n:.2f} ms per file (CPU {bare_cpu * 1e3 / n:.2f} ms)")
        print(f"rackqc ingest:            {ingest * 1e3 / n:.2f} ms per file (CPU of this process, the writer, "
              f"{ingest_cpu * 1e3 / n:.2f} ms, ratio {ingest_cpu / bare_cpu:.2f}; of the reader processes "
              f"{readers_cpu * 1e3 / n:.2f} ms, sampled; both {(ingest_cpu + readers_cpu) / bare_cpu:.2f}× the bare CPU)")
        print(f"ratio {ratio:.2f} (limit {LIMIT}) -> {'within' if ratio <= LIMIT else 'OVER'} the limit")
        print(f"DFQ reader: {dfq_rate:.0f} racks per second ({racks} racks in {len(dfq)} files)")
        print(f"(not counted: {sum(before.values()):.2f} s CPU the processes already alive had spent before the "
              f"timed run, the forkserver's imports)")
        if profile:
            pstats.Stats(profile).sort_stats("cumulative").print_stats(r"(pipeline|db)/.*\.py", 25)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
