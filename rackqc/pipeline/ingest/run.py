"""Nightly ingestion: every inbox file into the store, whole or not at all, never lost.

For each file: hash it; skip it if that content is already in (idempotent);
read it and write its samples to Parquet (in worker processes, ahead of the
database); write its rows in one transaction (atomic per file); then move it
to ``archive/``. A file that fails any check goes to ``quarantine/`` with its
error beside it and in the ingest log, and its samples are removed.

Files go through in batches of :data:`BATCH`: the batch's samples are made
durable by one file-system sync, then each file's transaction commits, then
the files move. Killed at any point, the next run finishes the job: a
committed file still in the inbox is recognised by its hash and only moved;
samples written for a file whose transaction never committed are overwritten
when it is ingested again (its run key is its content's hash).

Several ingesters may share one store (one per line, docs/ingest.md): the
content hash is unique in the ingest log, a file's transaction holds a lock on
its hash (PostgreSQL), and a row another ingester inserted first (the same
product, rack or gear set) makes the transaction retry and see it.
"""

from __future__ import annotations

import os
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from datetime import datetime
from functools import partial
from itertools import islice
from pathlib import Path

from sqlalchemy import Connection, bindparam, insert, select, text, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from rackqc.db import models
from rackqc.db.series import SeriesStore, run_key
from rackqc.domain.errors import ReadError
from rackqc.domain.product import Product
from rackqc.domain.records import BenchRun, CmmReport
from rackqc.pipeline.faults import storage_fault
from rackqc.pipeline.ingest import write as store
from rackqc.pipeline.ingest.filing import ERROR_SUFFIX, Destinations, destination, move, settle_waiting
from rackqc.pipeline.ingest.inbox import (
    InboxItem,
    changed_since_seen,
    entries,
    fingerprint,
    materialise_links,
    refusal,
    scan,
    settled,
    sha256_of,
)
from rackqc.pipeline.ingest.readers import registry
from rackqc.pipeline.ingest.safety import inbox_lock, refuse_store_inside
from rackqc.pipeline.parallel import process_pool, windowed_map

__all__ = ["BATCH", "EXIT_QUARANTINED", "Destinations", "IngestSummary", "ingest_inbox"]

#: Exit status of ``rackqc ingest`` when some files were quarantined (0: all went in).
EXIT_QUARANTINED = 3

INGESTED, SKIPPED, QUARANTINED = "ingested", "skipped", "quarantined"

#: Below this many files a process pool costs more to start than it saves (~1 s of imports).
_POOL_FROM = 16

#: Files per durability barrier: one sync of the series store instead of two fsyncs per file
#: (8 ms a file on the development VM); small enough that a crash redoes little.
BATCH = 16
#: Files handed to the workers at a time (rackqc.pipeline.parallel.windowed_map): enough to keep them
#: busy across a window's end, few enough that their results never pile up in this process, and
#: that the first window's hashing (:func:`_unread`), which the workers wait for, is short.
WINDOW = 16 * BATCH
#: Files a worker takes at a time, a batch: the writer waits for a whole batch anyway, and fewer, larger
#: messages cost the pool's threads in this process less (0.58 against 0.86-0.91 ms a file of its CPU
#: with 2 files a task, 615 files, docs/performance.md "The writer's share").
CHUNKSIZE = BATCH
#: Files hashed, then looked up in the ingest log, at a time (within every database's IN-list limit).
_HASH_CHUNK = 64

#: Transactions of one file tried this often when another ingester inserted the same key first.
_ATTEMPTS = 3


@dataclass
class IngestSummary:
    counts: Counter = field(default_factory=Counter)
    errors: list[tuple[str, str]] = field(default_factory=list)   # (file, message)
    waiting: list[str] = field(default_factory=list)
    settling: list[str] = field(default_factory=list)   # files changed within the settle time: the next run
    warnings: list[str] = field(default_factory=list)   # doubted, not refused: each names its file

    @property
    def exit_code(self) -> int:
        return EXIT_QUARANTINED if self.counts[QUARANTINED] else 0


@dataclass
class _Prepared:
    """What a worker made of one file: the reader's record and where its samples went, or the error."""

    started: datetime
    record: object = None
    series_path: str | None = None
    bench: dict | None = None          # a bench run's row (store.bench_values)
    error: str | None = None
    warnings: list[str] = field(default_factory=list)   # what the store doubted (write.py), for the log
    travel_mm: float | None = None     # a bench run's rack travel, checked against its product's


def ingest_inbox(inbox: Path, sessions: sessionmaker[Session], series: SeriesStore, dest: Destinations,
                 on_file: Callable[[Path, str], None] | None = None, keymap=None,
                 on_scan: Callable[[int], None] | None = None, workers: int | None = None,
                 settle_s: float = 0.0, copy_links: bool = False) -> IngestSummary:
    """Ingest every file below ``inbox``; ``on_scan(n_files)`` then ``on_file(path, outcome)`` report progress.

    Reading and writing samples, the CPU-bound part, runs in ``workers`` processes
    (default: one per core); the main process alone talks to the database and
    commits the files one by one, in inbox order. ``settle_s``: a file changed less
    than this many seconds ago is left for the next run (still being written).
    ``copy_links``: a link to a file is replaced by its bytes (else refused unread).
    Raises :class:`~rackqc.pipeline.faults.InboxRefused` if the store lies inside the
    inbox or another ingester holds the inbox.
    """
    inbox = Path(inbox)
    refuse_store_inside(inbox, [series.root, dest.archive, dest.quarantine, *_database_files(sessions)])
    with inbox_lock(inbox):
        return _ingest_locked(inbox, sessions, series, dest, on_file, keymap, on_scan, workers, settle_s, copy_links)


def _ingest_locked(inbox, sessions, series, dest, on_file, keymap, on_scan, workers, settle_s,
                   copy_links) -> IngestSummary:
    series.remove_stale_temporaries()          # what writers killed mid-file left
    if copy_links:
        materialise_links(inbox)
    items, waiting = scan(inbox)
    items, settling = settled(items, settle_s)
    if on_scan:
        on_scan(len(items))
    summary = IngestSummary(settling=[str(item.path) for item in settling])
    drawn: deque = deque()             # the jobs handed to the workers, in order: their results come in that order

    def jobs():
        for job in _unread(items, inbox, sessions, dest, summary, on_file):
            drawn.append(job)
            yield job

    prepare = partial(_prepare, series_root=series.root, keymap=keymap)
    cache = store.NightCache()
    # A pool for as few files as would be read: one that is given no job starts no process.
    with _executor(workers, len(items)) as pool:
        results = ((drawn.popleft(), prepared) for prepared in
                   windowed_map(pool, prepare, jobs(), WINDOW, chunksize=CHUNKSIZE))
        while batch := list(islice(results, BATCH)):
            for item, outcome, error, warnings in _ingest_batch(batch, inbox, sessions, series, dest, cache):
                summary.warnings += warnings
                _report(summary, item, outcome, error, on_file)
    summary.waiting = [str(p) for p in settle_waiting(waiting, inbox, dest)]
    return summary


def _unread(items: list[InboxItem], inbox: Path, sessions, dest: Destinations, summary: IngestSummary,
            on_file) -> Iterator[tuple[InboxItem, str]]:
    """(item, sha256) of each item whose content is not in the store yet, hashed as the workers ask for it.

    Hashed a chunk at a time, and looked up in the ingest log with one query a chunk, as
    :func:`rackqc.pipeline.parallel.windowed_map` draws the next window while the workers read the
    current one: hashing the whole inbox first kept the workers idle (0.17 ms a file, a seventh of
    the bare read's time, in this process alone). A file written to while it was hashed is left
    for the next run; one whose content is in already (a run killed after its commit) is only moved.
    """
    for start in range(0, len(items), _HASH_CHUNK):
        hashed = []
        for item in items[start:start + _HASH_CHUNK]:
            sha = fingerprint(item.path)
            if changed_since_seen(item):        # written to while it was hashed: still arriving
                summary.settling.append(str(item.path))
            else:
                hashed.append((item, sha))
        done = _already_ingested(sessions, [sha for _, sha in hashed])
        for item, sha in hashed:
            if sha in done:
                move(item, inbox, dest.archive)            # finishes a run killed after its commit
                _report(summary, item, SKIPPED, None, on_file)
            else:
                yield item, sha


def _database_files(sessions) -> list[Path]:
    """The SQLite file (and its -wal, -shm) the sessions write; none for a server database."""
    url = sessions.kw["bind"].url
    if url.get_backend_name() != "sqlite" or not url.database or url.database == ":memory:":
        return []
    return [Path(url.database + suffix) for suffix in ("", "-wal", "-shm")]


def _ingest_batch(batch: list, inbox: Path, sessions, series: SeriesStore, dest: Destinations,
                  cache: store.NightCache) -> list:
    """Samples durable, then the files' transactions, then the files filed, in that order.

    Consecutive bench files share one transaction (:func:`_store_benches`); products, CMM
    reports and whatever that transaction leaves have one each, in inbox order. A crash before
    a commit leaves its files in the inbox and their samples orphans that the rerun overwrites;
    a crash after it leaves committed files in the inbox, which are only moved.
    """
    series.sync()
    decided, benches = [], []
    for (item, sha), prepared in batch:
        archived = destination(item.path, inbox, dest.archive, sha)
        if prepared.error is None and isinstance(prepared.record, BenchRun):
            benches.append((item, sha, prepared, archived))
            continue
        decided += _decide_benches(benches, inbox, sessions, series, dest, cache)
        benches = []
        decided.append(_decide(item, sha, prepared, archived, inbox, sessions, series, dest))
    decided += _decide_benches(benches, inbox, sessions, series, dest, cache)
    for item, outcome, error, target, _ in decided:
        move(item, inbox, dest.quarantine if outcome == QUARANTINED else dest.archive, target)
        if outcome == QUARANTINED:
            target.with_name(target.name + ERROR_SUFFIX).write_text(error + "\n", encoding="utf-8")
    return [(item, outcome, error, prepared.warnings if outcome == INGESTED else [])
            for item, outcome, error, _, prepared in decided]


def _decide(item: InboxItem, sha: str, prepared: _Prepared, archived: Path, inbox: Path, sessions,
            series: SeriesStore, dest: Destinations, committed: tuple[str, str | None] | None = None) -> tuple:
    """(item, outcome, error, where the file goes, prepared): ``committed`` if its transaction ran
    already, else one of its own; a quarantined file's log row and samples settled."""
    outcome, error = committed or _commit(item, sha, prepared, archived, sessions, series)
    target = archived
    if outcome == QUARANTINED:
        target = destination(item.path, inbox, dest.quarantine, sha)
        if not _quarantine(item, sha, prepared, error, target, sessions, series):
            outcome, error, target = SKIPPED, None, archived   # another ingester stored it meanwhile
    return item, outcome, error, target, prepared


def _decide_benches(benches: list, inbox: Path, sessions, series: SeriesStore, dest: Destinations,
                    cache: store.NightCache) -> list:
    """:func:`_decide` for consecutive bench files, stored together where they can be."""
    committed = _store_benches(benches, sessions, series, cache) if benches else {}
    return [_decide(item, sha, prepared, archived, inbox, sessions, series, dest, committed.get(sha))
            for item, sha, prepared, archived in benches]


def _store_benches(benches: list, sessions, series: SeriesStore, cache: store.NightCache) -> dict:
    """Bench files' rows in one transaction (:func:`rackqc.pipeline.ingest.write.store_benches`);
    returns sha -> (outcome, error) of the files it settled.

    A file refused by the checks is left out whole and quarantined after; the others commit
    together. A file seen before without going in (quarantined once, its log row has a history),
    or whose samples another ingester removed, takes the one-file path, as do all of them if the
    transaction fails (another ingester inserted the same gear set first, the same content twice in
    the batch, a file gone from the inbox, a full disk): one transaction a file, retried, finds out
    which file that was, quarantines it or stops the run with StorageFault, as before.
    """
    shas = [sha for _, sha, _, _ in benches]
    try:
        with sessions.begin() as session:
            conn = session.connection()
            _lock(conn, *shas)
            seen = dict(conn.execute(_LOG_STATUS_BY_SHAS, {"shas": shas}).all())
            settled = {sha: (SKIPPED, None) for sha in shas if seen.get(sha) == INGESTED}
            fresh = [(sha, _bench_file(item, sha, prepared, archived)) for item, sha, prepared, archived in benches
                     if sha not in seen and series.exists(prepared.series_path)]
            refused = store.store_benches(conn, [f for _, f in fresh], cache)
            settled |= {sha: (QUARANTINED, refused[k]) if k in refused else (INGESTED, None)
                        for k, (sha, _) in enumerate(fresh)}
        return settled
    except Exception:  # noqa: BLE001 - rolled back whole; the one-file path settles each file as it always did
        return {}


def _bench_file(item: InboxItem, sha: str, prepared: _Prepared, archived: Path) -> store.BenchFile:
    log_row = dict(sha256=sha, file_name=item.path.name, size_bytes=item.path.lstat().st_size, kind=item.kind,
                   status=INGESTED, error=None, stored_as=str(archived), started_at=prepared.started,
                   finished_at=datetime.now())
    return store.BenchFile(prepared.record, prepared.bench, prepared.travel_mm, prepared.series_path, log_row)


def _prepare(job: tuple[InboxItem, str], series_root: Path, keymap) -> _Prepared:
    """Read one file and write its samples (durable later, per batch); runs in a worker, touches no database."""
    item, sha = job
    prepared = _Prepared(started=datetime.now())
    try:
        if item.refused is not None:
            raise ReadError(item.path, "file", f"'{item.path.name}' {item.refused}; it was not read",
                            "a regular file (links are copied in only with symlinks = \"copy\" in rackqc.toml)")
        if item.kind is None:
            raise ReadError(item.path, "file name", f"no reader for '{item.path.name}'",
                            f"a file a reader claims: {registry().expected()}")
        record = _read(item, keymap)
        if isinstance(record, BenchRun):
            prepared.series_path = _write_samples(SeriesStore(series_root), record, sha, durable=False)
            prepared.bench = store.bench_values(record)
            prepared.travel_mm = store.travel_mm(record)
            # The samples are stored: the database writer needs the header only, and sending the
            # samples back to it cost it as much time as a file's SQL.
            record = replace(record, columns={})
        prepared.record = record
    except Exception as exc:  # noqa: BLE001 - any failure quarantines the file, nothing is half-stored
        prepared.error = _message(item.path, exc)
    return prepared


def _write_samples(series: SeriesStore, run, sha: str, durable: bool) -> str:
    return series.write_run(run.meta.gear_set_serial, run_key(run.meta.test, sha), run.columns, durable=durable)


def _commit(item: InboxItem, sha: str, prepared: _Prepared, archived: Path, sessions,
            series: SeriesStore) -> tuple[str, str | None]:
    """Store what was prepared in one transaction: ingested, skipped (in already) or quarantined."""
    if prepared.error is not None:
        return QUARANTINED, prepared.error
    try:
        return (INGESTED if _store(item, sha, prepared, archived, sessions, series) else SKIPPED), None
    except Exception as exc:  # noqa: BLE001 - as in _prepare
        return QUARANTINED, _message(item.path, exc)


def _store(item: InboxItem, sha: str, prepared: _Prepared, archived: Path, sessions, series: SeriesStore) -> bool:
    """The file's rows in one transaction; False if its content is in already (this inbox or another ingester's).

    A unique key that another ingester inserted first (the same product, rack or gear set
    from another line) fails the transaction: it is rolled back and tried again, now seeing that row.
    """
    for attempt in range(_ATTEMPTS):
        try:
            with sessions.begin() as session:
                conn = session.connection()
                _lock(conn, sha)
                log_id = _log_row(conn, item, sha, prepared.started, INGESTED, None, archived)
                if log_id is None:
                    return False
                prepared.warnings = _store_record(conn, item, prepared, log_id, series, sha)
                if prepared.warnings:
                    earlier = conn.scalar(select(_LOG.c.warnings).where(_LOG.c.id == log_id))
                    conn.execute(_LOG_UPDATE, {"log_id": log_id,
                                               "warnings": "\n".join(filter(None, [earlier, *prepared.warnings]))})
            return True
        except IntegrityError:
            if attempt == _ATTEMPTS - 1:
                raise
    raise AssertionError("unreachable")


def _store_record(conn: Connection, item: InboxItem, prepared: _Prepared, log_id: int, series: SeriesStore,
                  sha: str) -> list[str]:
    """Store the record by its type; returns the warnings for the ingest log."""
    record = prepared.record
    if isinstance(record, Product):
        return store.store_product(conn, record, log_id)
    if isinstance(record, CmmReport):
        return store.store_cmm(conn, record, log_id, str(item.path))
    if isinstance(record, BenchRun):
        store.pair_gear_set(conn, record)
        store.check_travel(conn, record, prepared.travel_mm)
        if not series.exists(prepared.series_path):
            # Another ingester quarantined the same content and removed the samples (we hold the lock
            # now); the worker kept no samples, so the file (still in the inbox) is read again.
            _write_samples(series, _read(item, keymap=None), sha, durable=True)
        store.store_bench(conn, prepared.bench, log_id, prepared.series_path)
        return []
    raise ReadError(item.path, f"reader '{item.kind}'", f"returned a {type(record).__name__}",
                    "a Product, CmmReport or BenchRun (rackqc.pipeline.ingest.readers)")


def _quarantine(item: InboxItem, sha: str, prepared: _Prepared, message: str, target: Path, sessions,
                series: SeriesStore) -> bool:
    """Log the file as quarantined and remove its samples; False if its content was ingested meanwhile."""
    with sessions.begin() as session:
        conn = session.connection()
        _lock(conn, sha)
        if _log_row(conn, item, sha, prepared.started, QUARANTINED, message, target) is None:
            return False
        if prepared.series_path:
            # Samples of a file whose rows did not commit are ours to remove: the file itself is kept.
            series.remove(prepared.series_path)
    return True


def _read(item: InboxItem, keymap):
    return registry().by_kind(item.kind).read(item.path, keymap=keymap)


def _message(path: Path, exc: Exception) -> str:
    """A reader's error as it is; a failure no reader foresaw by its first line (the store is untouched).

    A full disk or a read-only store is no fault of the file: StorageFault stops the run and the
    file waits in the inbox instead of being quarantined (rackqc.pipeline.faults).
    """
    if isinstance(exc, ReadError):
        return str(exc)
    fault = storage_fault(exc)
    if fault is not None:
        raise fault from exc
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    where = _line_of(exc)
    return (f"{path}: {where}: the reader failed on this file ({type(exc).__name__}: {first[:200]}) "
            f"(expected a file the reader can parse; the file is kept in quarantine, report this message)")


def _line_of(exc: Exception) -> str:
    """Where in the file a reader's unforeseen failure was, if the exception says (csv, TOML, JSON do)."""
    for attribute in ("line_num", "lineno"):
        if isinstance(getattr(exc, attribute, None), int):
            return f"line {getattr(exc, attribute)}"
    return "line unknown"


_LOG = models.IngestLog.__table__
_LOG_BY_SHA = select(_LOG.c.id, _LOG.c.status, _LOG.c.error, _LOG.c.finished_at, _LOG.c.warnings).where(
    _LOG.c.sha256 == bindparam("sha"))
_LOG_INSERT = insert(_LOG).returning(_LOG.c.id)
_LOG_UPDATE = update(_LOG).where(_LOG.c.id == bindparam("log_id"))
_LOG_STATUS_BY_SHAS = select(_LOG.c.sha256, _LOG.c.status).where(_LOG.c.sha256.in_(bindparam("shas", expanding=True)))
_PG_LOCKS = text("SELECT pg_advisory_xact_lock(k) FROM (SELECT unnest(CAST(:keys AS bigint[])) AS k ORDER BY k) AS ks")


def _log_row(conn: Connection, item: InboxItem, sha: str, started: datetime, status: str, error: str | None,
             stored_as: Path) -> int | None:
    """Insert or update the file's ingest-log row; None (and nothing written) if its content is ingested already."""
    known = conn.execute(_LOG_BY_SHA, {"sha": sha}).first()
    if known is not None and known.status == INGESTED:
        return None
    values = dict(file_name=item.path.name, size_bytes=item.path.lstat().st_size, kind=item.kind, status=status,
                  error=error, stored_as=str(stored_as), started_at=started, finished_at=datetime.now())
    if known is None:
        return conn.scalar(_LOG_INSERT, {"sha256": sha, **values})
    # The row is the content's, whatever became of it; its earlier quarantines stay in its history.
    history = [known.warnings] if known.warnings else []
    if known.error:
        history.append(f"quarantined until {known.finished_at:%Y-%m-%d %H:%M:%S}: {known.error}")
    conn.execute(_LOG_UPDATE, {"log_id": known.id, **values, "warnings": "\n".join(history) or None})
    return known.id


def _lock(conn: Connection, *shas: str) -> None:
    """Serialise the transactions of one content across ingesters (PostgreSQL; SQLite has one writer).

    Several contents' locks are taken in ascending order, before the transaction writes anything:
    two batches that share contents then never wait on each other in a circle."""
    if conn.dialect.name == "postgresql":
        conn.execute(_PG_LOCKS, {"keys": sorted({int(sha[:15], 16) for sha in shas})})


def _already_ingested(sessions, shas: list[str]) -> set[str]:
    found: set[str] = set()
    with sessions() as session:
        for start in range(0, len(shas), 500):          # keeps the IN list within every database's limit
            found.update(session.scalars(select(models.IngestLog.sha256).where(
                models.IngestLog.sha256.in_(shas[start:start + 500]), models.IngestLog.status == INGESTED)))
    return found


def _executor(workers: int | None, n_jobs: int):
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers <= 1 or n_jobs < _POOL_FROM:
        return _InProcess()
    return process_pool(workers, preload=["rackqc.pipeline.ingest.run"])    # the readers imported once


class _InProcess:
    """The executor interface, run in this process."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    @staticmethod
    def map(fn, jobs, chunksize=1):
        return map(fn, jobs)


def _report(summary: IngestSummary, item: InboxItem, outcome: str, error: str | None, on_file) -> None:
    summary.counts[outcome] += 1
    if error:
        summary.errors.append((str(item.path), error))
    if on_file:
        on_file(item.path, outcome)


def remove_uncommitted_samples(inbox: Path, sessions, series_root: Path) -> list[Path]:
    """Remove the Parquet samples of inbox files whose rows never committed; returns what it removed.

    A bench run's samples are ``<test>_<sha256[:12]>.parquet`` (rackqc.db.series.run_key), so the
    files still in the inbox say which samples were this run's; those a committed bench run
    names stay. Reading the store works on a full disk and on a read-only database.
    """
    prefixes = {sha256_of(p)[:12] for p in entries(Path(inbox)) if refusal(p) is None}
    with sessions() as session:
        committed = set(session.scalars(select(models.BenchRun.series_path)))
    removed = []
    for path in Path(series_root).glob("gear_set=*/*.parquet"):
        relative = str(path.relative_to(series_root))
        if path.stem.rsplit("_", 1)[-1] in prefixes and relative not in committed:
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed
