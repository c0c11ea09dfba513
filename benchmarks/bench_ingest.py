"""Ingest speed: bench logs against reading the same files with pyarrow / npTDMS alone.

    python benchmarks/bench_ingest.py [--sets 100] [--workers N] [--profile] [--steps] [--codecs]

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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sets", type=int, default=100)
    parser.add_argument("--workers", type=int, default=None, help="ingest worker processes (default: one per core)")
    parser.add_argument("--profile", action="store_true", help="cProfile the timed ingestion (CPU clock)")
    parser.add_argument("--codecs", action="store_true",
                        help="also compare Parquet codecs on the same runs: write and read CPU, size")
    parser.add_argument("--steps", action="store_true",
                        help="also time each step of a reader process on the same files, no profiler (CPU ms a file)")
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
