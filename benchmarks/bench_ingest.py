"""Ingest speed: bench logs against reading the same files with pyarrow / npTDMS alone.

    python benchmarks/bench_ingest.py [--sets 100] [--workers N] [--pairs 3] [--profile] [--steps] [--codecs]

Generates a plant, then times the ingestion of its bench logs (read, check,
Parquet, SQL, archive) against the bare library reads of the same files, in
``--pairs`` pairs run in alternation: the bare read, then the ingest into a fresh
inbox, data folder and store (its product and CMM files ingested first, not timed).
Each pair's ratio is the ingest's wall time over the bare read's just before it, and
the verdict is the median pair's: on a machine whose speed drifts by 25-45 % within
an hour, a bare read and an ingest minutes apart compare the two moments, not the
code. The limit (issue 15) is a ratio of 1.5. Also prints DFQ racks per second, and
each pass's CPU time beside the wall time, of this process (the single database writer)
and of the reader processes (sampled, less what the processes alive at the pass's start,
the forkserver, had spent before it): on a shared machine the wall time says
as much about the neighbours as about the code, the CPU times do not. With
``--workers 1`` this process does all of the work. ``--profile`` runs the timed
ingestions under cProfile on the CPU clock and prints where the time went (with
``--workers 1``, so that the readers run in this process). ``--steps`` then times each
step of a reader process on the same files in this process, without a profiler (cProfile
inflates the many small Python calls of the checks two- to threefold and does not see
pyarrow's threads).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import psutil
import pyarrow.csv as pacsv
from bench_nightly import sample_tree
from nptdms import TdmsFile

from rackqc.pipeline.ingest.dfq import read_dfq
from rackqc.pipeline.stages import run_ingest
from rackqc.sample_data.plant import generate_plant

LIMIT = 1.5

#: Passes over the files for ``--steps``; each step's figure is its fastest pass (the others were slowed by neighbours).
STEP_PASSES = 3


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


def reader_steps(files: list[Path], scratch: Path) -> dict[str, float]:
    """CPU ms a file of each step a bench reader process takes, in this process, without a profiler.

    The fastest of STEP_PASSES passes per step. "read and check" is the reader registry's read
    (parse, header and contract checks, units, strokes); the Parquet steps are those of
    ``SeriesStore.write_run`` taken apart (to_table, encoding into memory, the file's creation,
    write and rename); statistics are the run's SQL row (``write.bench_values``).
    """
    from rackqc.db import series
    from rackqc.pipeline.ingest import write as store
    from rackqc.pipeline.ingest.readers import registry

    reader = registry()
    runs = [reader.for_name(p.name).read(p) for p in files]
    tables = [series.to_table(r.columns) for r in runs]
    payloads = [series._encode(t) for t in tables]

    def best(step, items) -> float:
        fastest = float("inf")
        for k in range(STEP_PASSES):
            cpu = time.process_time()
            for i, item in enumerate(items):
                step(k, i, item)
            fastest = min(fastest, time.process_time() - cpu)
        return fastest * 1e3 / len(items)

    def write_file(k, i, payload) -> None:      # write_run's file handling, on bytes encoded already
        folder = scratch / f"pass{k}" / f"gear_set={i}"
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".run.", suffix=".tmp")
        os.fchmod(fd, 0o644)
        series._write_all(fd, payload)
        os.close(fd)
        os.replace(tmp, folder / "run.parquet")

    csv = [p for p in files if p.suffix == ".csv"]
    tdms = [p for p in files if p.suffix == ".tdms"]
    return {
        f"bare read, CSV ({len(csv)} files)": best(lambda k, i, p: bare_read_seconds([p]), csv),
        "read and check, CSV": best(lambda k, i, p: reader.for_name(p.name).read(p), csv),
        f"bare read, TDMS ({len(tdms)} files)": best(lambda k, i, p: bare_read_seconds([p]), tdms),
        "read and check, TDMS": best(lambda k, i, p: reader.for_name(p.name).read(p), tdms),
        "to_table": best(lambda k, i, r: series.to_table(r.columns), runs),
        "Parquet encode (in memory)": best(lambda k, i, t: series._encode(t), tables),
        "file: create, write, rename": best(write_file, payloads),
        "statistics and row (bench_values)": best(lambda k, i, r: store.bench_values(r), runs),
    }


#: Parquet codecs --codecs compares: (label, compression, BYTE_STREAM_SPLIT for the float columns).
CODECS = (("snappy (until 2026-12-20)", "snappy", False), ("LZ4_RAW + byte-stream split (stored)", "lz4_raw", True),
          ("LZ4_RAW", "lz4_raw", False), ("none", "none", False))


def codec_costs(files: list[Path], scratch: Path) -> list[tuple[str, float, float, float]]:
    """(codec, encode and write CPU ms a run, read CPU ms a run, kB a run) of the files' runs.

    Variants interleaved pass by pass, fastest of STEP_PASSES for each; the read is
    ``SeriesStore.read_arrays`` of every column, what the compute stage does.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from rackqc.db import series
    from rackqc.pipeline.ingest.readers import registry

    tables = [series.to_table(registry().for_name(p.name).read(p).columns) for p in files]
    write_ms = {label: float("inf") for label, *_ in CODECS}
    read_ms, size_kb = dict(write_ms), {}
    for k in range(STEP_PASSES):
        for label, compression, split in CODECS:
            folder = scratch / f"codec{k}-{compression}-{split}"
            folder.mkdir(parents=True)
            options = dict(series.WRITE_OPTIONS, compression=compression)
            cpu = time.process_time()
            for i, table in enumerate(tables):
                floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
                sink = pa.BufferOutputStream()
                pq.write_table(table, sink, use_byte_stream_split=floats if split else False, **options)
                (folder / f"{i}.parquet").write_bytes(sink.getvalue())
            write_ms[label] = min(write_ms[label], (time.process_time() - cpu) * 1e3 / len(tables))
            store = series.SeriesStore(folder)
            cpu = time.process_time()
            for i, table in enumerate(tables):
                store.read_arrays(f"{i}.parquet", table.column_names)
            read_ms[label] = min(read_ms[label], (time.process_time() - cpu) * 1e3 / len(tables))
            size_kb[label] = sum(p.stat().st_size for p in folder.iterdir()) / 1e3 / len(tables)
    return [(label, write_ms[label], read_ms[label], size_kb[label]) for label, *_ in CODECS]


#: Pairs of passes (bare read, then ingest) in alternation; the verdict is the median pair's ratio.
PAIRS = 3
#: Seconds between samples of the reader processes' CPU. Every 0.05 s the sampling itself cost
#: 0.1-0.5 ms a file (615 files), load on the two cores the ingest runs on; the workers idle at the
#: end of a pass, waiting for the writer, so the last interval they are not sampled costs them little.
SAMPLE_S = 0.2


@dataclass
class IngestPass:
    """One timed ingestion of the bench logs into a fresh store: seconds of wall and CPU."""

    wall_s: float
    writer_cpu_s: float       # this process, the database writer (with --workers 1, all of the work), less the sampler
    readers_cpu_s: float      # the reader processes, sampled, less what each had spent before the pass
    not_counted_s: float      # what the processes alive at the start had spent before it (the forkserver's imports)
    load: float               # 1-minute load average at the start


def pair_ratios(bare_s: list[float], ingest_s: list[float]) -> tuple[list[float], float]:
    """Each pair's ingest / bare wall ratio, and their median: each ingest pass against the bare
    read just before it, so that a machine whose speed drifts within the run moves both alike."""
    ratios = [ingest / bare for bare, ingest in zip(bare_s, ingest_s, strict=True)]
    return ratios, statistics.median(ratios)


def ingest_pass(template: Path, staged: Path, folder: Path, workers: int | None,
                profile: cProfile.Profile | None) -> IngestPass:
    """Ingest the products and CMM reports of ``template`` (not timed), then the bench logs of
    ``staged`` (timed), into a fresh inbox, data folder and SQLite store under ``folder``."""
    inbox, data = folder / "inbox", folder / "data"
    db = f"sqlite:///{data / 'rackqc.sqlite'}"
    shutil.copytree(template, inbox)
    run_ingest(inbox, data, db, settle_s=0)          # products and CMM: not timed
    shutil.copytree(staged, inbox / "bench")
    load = os.getloadavg()[0]
    me = psutil.Process()
    workers_cpu: dict[int, float] = {}
    watcher_cpu = [0.0]
    done = threading.Event()

    def watch() -> None:          # the reader processes' CPU, sampled: they end before we could ask
        while not done.wait(SAMPLE_S):
            for child in me.children():
                sample_tree(child, workers_cpu)
        # Sampling /proc is this process's CPU too, but not the writer's: it is subtracted.
        watcher_cpu[0] = time.thread_time()

    # The forkserver, started by the untimed ingest above or an earlier pass, is alive already and has
    # spent its imports' CPU (1-2 s): only what each process spends from here on is the timed run's.
    before: dict[int, float] = {}
    for child in me.children():
        sample_tree(child, before)
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    start, cpu = time.perf_counter(), time.process_time()
    if profile:
        profile.enable()
    summary = run_ingest(inbox, data, db, workers=workers, settle_s=0)
    if profile:
        profile.disable()
    wall, writer_cpu = time.perf_counter() - start, time.process_time() - cpu
    done.set()
    watcher.join()
    writer_cpu -= watcher_cpu[0]
    n = sum(1 for p in staged.rglob("*") if p.is_file())
    assert summary.counts["ingested"] == n, summary.counts
    readers_cpu = sum(seconds - before.get(pid, 0.0) for pid, seconds in workers_cpu.items())
    return IngestPass(wall, writer_cpu, readers_cpu, sum(before.values()), load)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sets", type=int, default=100)
    parser.add_argument("--workers", type=int, default=None, help="ingest worker processes (default: one per core)")
    parser.add_argument("--pairs", type=int, default=PAIRS,
                        help="pairs of passes, bare read then ingest, in alternation (the median pair decides)")
    parser.add_argument("--profile", action="store_true", help="cProfile the timed ingestions (CPU clock)")
    parser.add_argument("--codecs", action="store_true",
                        help="also compare Parquet codecs on the same runs: write and read CPU, size")
    parser.add_argument("--steps", action="store_true",
                        help="also time each step of a reader process on the same files, no profiler (CPU ms a file)")
    args = parser.parse_args()
    profile = cProfile.Profile(time.process_time) if args.profile else None
    work = Path(tempfile.mkdtemp(prefix="rackqc-bench-ingest-"))
    try:
        generate_plant(work / "plant", n_sets=args.sets, seed=7)
        template = work / "plant" / "inbox"             # products and CMM reports, copied into each pass's inbox
        staged = work / "bench"
        shutil.move(str(template / "bench"), str(staged))
        files = sorted(p for p in staged.rglob("*") if p.is_file())
        n = len(files)

        dfq = sorted(template.rglob("*.dfq"))
        start = time.perf_counter()
        racks = sum(read_dfq(p).values["rack_serial"].nunique() for p in dfq)
        dfq_rate = racks / (time.perf_counter() - start)

        print(f"bench logs: {n} files, {sum(p.stat().st_size for p in files) / 1e6:.1f} MB; {args.pairs} pairs "
              f"of passes in alternation: the bare read, then the ingest into a fresh store")
        bare, passes = [], []
        for k in range(args.pairs):
            bare_s, bare_cpu = bare_read_seconds(files)
            run = ingest_pass(template, staged, work / f"pass{k}", args.workers, profile)
            shutil.rmtree(work / f"pass{k}")                   # its archive and series: the disk, not the time
            bare.append(bare_s)
            passes.append(run)
            print(f"pair {k + 1} (load {run.load:.1f}): bare read {bare_s * 1e3 / n:.2f} ms a file "
                  f"(CPU {bare_cpu * 1e3 / n:.2f} ms), ingest {run.wall_s * 1e3 / n:.2f} ms: "
                  f"ratio {run.wall_s / bare_s:.2f}; CPU a file: writer (this process) "
                  f"{run.writer_cpu_s * 1e3 / n:.2f} ms, readers {run.readers_cpu_s * 1e3 / n:.2f} ms (sampled), "
                  f"both {(run.writer_cpu_s + run.readers_cpu_s) / bare_cpu:.2f}x the bare read's CPU; "
                  f"not counted: {run.not_counted_s:.2f} s the processes alive at the start had spent")
        ratios, ratio = pair_ratios(bare, [run.wall_s for run in passes])
        print(f"ratio, median of {len(ratios)} pairs: {ratio:.2f} (pairs {', '.join(f'{r:.2f}' for r in ratios)}; "
              f"limit {LIMIT}) -> {'within' if ratio <= LIMIT else 'OVER'} the limit")
        print(f"DFQ reader: {dfq_rate:.0f} racks per second ({racks} racks in {len(dfq)} files)")
        if profile:
            pstats.Stats(profile).sort_stats("cumulative").print_stats(r"(pipeline|db)/.*\.py", 25)
        if args.steps:
            print(f"reader steps, CPU ms a file (fastest of {STEP_PASSES} passes, this process, no profiler):")
            for step, ms in reader_steps(files, work / "steps").items():
                print(f"  {step:36} {ms:.3f}")
        if args.codecs:
            print(f"Parquet codecs, CPU ms a run (fastest of {STEP_PASSES} interleaved passes) and size:")
            for label, write_ms, read_ms, kb in codec_costs(files, work / "codecs"):
                print(f"  {label:38} encode + write {write_ms:.3f}, read {read_ms:.3f}, {kb:.0f} kB")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
