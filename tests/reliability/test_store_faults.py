"""A full disk or a read-only store: a clear error naming the store, nothing half-written, no file lost.

The faults are real, not monkeypatched: the data folder lives on a tiny tmpfs
(mounted by the test when it runs as root, as CI does), filled to the brim or
remounted read-only; for PostgreSQL the database itself is made read-only
(``default_transaction_read_only``). Without root the tmpfs cases use
RLIMIT_FSIZE on the stage's process instead (SIGXFSZ ignored, so a write past
the limit fails with EFBIG), and the read-only ones are skipped (chmod would not
stop root, and without root there is no read-only mount to make).

Each fault hits two stages of the second night, the one that brings the bench
files after the product and the CMM reports: ingest, and the quality stage,
which must replace the first night's classes and flags. Compute on a full disk
comes last.
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
from collections import Counter
from contextlib import closing, contextmanager
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from rackqc.pipeline.stages import run_quality

from plantfiles import EXAMPLES, store_content
from storedump import parquet_files, store_dump

pytestmark = pytest.mark.slow

ROOT = os.geteuid() == 0
BENCH = [p for p in EXAMPLES if p.parent.name == "bench"]
FIRST = [p for p in EXAMPLES if p.parent.name != "bench"]      # product and CMM reports
DISK_FULL = ["tmpfs", "rlimit"] if ROOT else ["rlimit"]
#: What a full disk leaves a stage to write, besides the 32 kB of SQLite's shared-memory index that
#: opening the store takes: more than the quality stage's first transaction (the late report's class),
#: less than its second (the gear sets' rows and flags), measured: the fault lands between the two.
ROOM, SHM = 44 * 1024, 32 * 1024
#: What the message says of a full disk: the errno's text, SQLite's or the size limit's.
FULL = ("no space left", "disk is full", "size limit")


def rackqc(args: list[str], data: Path, url: str, fsize: int | None = None) -> subprocess.CompletedProcess:
    def limit():                                  # runs in the child before exec
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return subprocess.run([sys.executable, "-m", "rackqc.cli", *args, "--data", str(data), "--db", url],
                          capture_output=True, text=True, preexec_fn=limit if fsize else None,
                          env={**os.environ, "COLUMNS": "200"})


def ingest(inbox: Path, data: Path, url: str, fsize: int | None = None) -> subprocess.CompletedProcess:
    return rackqc(["ingest", str(inbox)], data, url, fsize)


def copy_in(files: list[Path], inbox: Path) -> set[str]:
    for path in files:
        (inbox / path.parent.name).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, inbox / path.parent.name / path.name)
    return {p.name for p in files}


def first_night(inbox: Path, data: Path, url: str) -> tuple[dict, dict, set[str]]:
    """Product and CMM reports ingested; the store and its Parquet files then, and the bench files now waiting."""
    copy_in(FIRST, inbox)
    assert ingest(inbox, data, url).returncode == 0
    return store_content(url), parquet_files(data / "series"), copy_in(BENCH, inbox)


def names(folder: Path) -> set[str]:
    return {p.name for p in folder.rglob("*") if p.is_file()} if folder.exists() else set()


class Ingest:
    """The second night's ingest: the bench files arrive after the product and the CMM reports."""

    def __init__(self, data: Path, url: str, tmp_path: Path, copy_store):
        self.data, self.url, self.inbox = data, url, tmp_path / "inbox"

    def prepare(self) -> None:
        self.before, self.files_before, self.waiting = first_night(self.inbox, self.data, self.url)

    def run(self, fsize: int | None = None) -> subprocess.CompletedProcess:
        return ingest(self.inbox, self.data, self.url, fsize)

    def assert_untouched(self) -> None:
        assert names(self.inbox) == self.waiting, "a good file left the inbox unstored"
        assert names(self.data / "quarantine") == set(), "a good file was quarantined for the store's fault"
        assert store_content(self.url) == self.before
        assert parquet_files(self.data / "series") == self.files_before   # nothing half-written, no orphan samples

    def assert_rerun(self) -> None:
        assert self.run().returncode == 0
        assert names(self.inbox) == set() and {p.name for p in BENCH} <= names(self.data / "archive")


#: A CMM report that comes with the bench files: the second night's quality stage commits its class first.
LATE = [p for p in FIRST if p.name == "CMM1_20261130_b.dfq"]
#: The quality tables by the transaction that writes them (rackqc.pipeline.quality.run): the reports'
#: classes, then the gear sets' rows with their flags.
QUALITY_COMMITS = (("rack_quality",), ("gear_set_quality", "quality_flags"))
QUALITY_TABLES = {t for tables in QUALITY_COMMITS for t in tables}


class Quality:
    """The second night's quality stage: the first night's racks judged, a late CMM report and the bench runs
    stored since."""

    def __init__(self, data: Path, url: str, tmp_path: Path, copy_store):
        self.data, self.url, self.inbox, self.copy_store = data, url, tmp_path / "inbox", copy_store

    def prepare(self) -> None:
        copy_in([p for p in FIRST if p not in LATE], self.inbox)
        assert ingest(self.inbox, self.data, self.url).returncode == 0
        run_quality(self.data, self.url)                                    # the first night's judgement
        copy_in(LATE + BENCH, self.inbox)
        assert ingest(self.inbox, self.data, self.url).returncode == 0
        self.before, self.files_before = store_dump(self.url, [self.data]), parquet_files(self.data / "series")
        # What an uninterrupted run makes of this store: the stage on a copy of it.
        reference = self.copy_store(self.url)
        run_quality(self.data, reference)
        self.complete = store_dump(reference, [self.data])
        assert all(self.complete[t] != self.before[t] for tables in QUALITY_COMMITS for t in tables), "nothing due"

    def run(self, fsize: int | None = None) -> subprocess.CompletedProcess:
        return rackqc(["quality"], self.data, self.url, fsize)

    def assert_untouched(self) -> None:
        after = store_dump(self.url, [self.data])
        states = {}                                     # what commits together is all as before or all complete
        for tables in QUALITY_COMMITS:
            now = [after[t] for t in tables]
            states[" + ".join(tables)] = ("as before" if now == [self.before[t] for t in tables] else
                                          "complete" if now == [self.complete[t] for t in tables] else "partial")
        print(f"quality tables after the fault: {states}")                     # quoted in docs/reliability.md
        assert "partial" not in states.values(), states
        assert {t: v for t, v in after.items() if t not in QUALITY_TABLES} == \
               {t: v for t, v in self.before.items() if t not in QUALITY_TABLES}
        assert parquet_files(self.data / "series") == self.files_before

    def assert_rerun(self) -> None:
        assert self.run().returncode == 0
        assert store_dump(self.url, [self.data]) == self.complete


STAGES = pytest.mark.parametrize("stage", [Ingest, Quality], ids=["ingest", "quality"])


@pytest.fixture
def tmpfs(tmp_path):
    """A fresh 16 MB tmpfs, unmounted afterwards; None without root."""
    if not ROOT:
        yield None
        return
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount)], capture_output=True,
                          text=True)
    if done.returncode:          # root without CAP_SYS_ADMIN (a restricted container)
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=True)


@contextmanager
def _server(url: str):
    """A connection to the PostgreSQL server of ``url`` outside its database, for CREATE/ALTER/DROP DATABASE."""
    admin = create_engine(make_url(url).set(database="postgres"), isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            yield conn
    finally:
        admin.dispose()


@pytest.fixture
def copy_store(tmp_path):
    """copy(url) -> the url of a copy of that store as it is now (SQLite: a file outside the data folder;
    PostgreSQL: a database made from it as a template, dropped afterwards)."""
    made = []

    def copy(url: str) -> str:
        source = make_url(url)
        if source.get_backend_name() == "sqlite":
            target = tmp_path / "copy.sqlite"
            with closing(sqlite3.connect(source.database)) as src, closing(sqlite3.connect(target)) as dst:
                src.backup(dst)
            return f"sqlite:///{target}"
        made.append(copied := source.set(database=f"{source.database}_copy"))
        with _server(url) as conn:
            conn.execute(text(f'CREATE DATABASE "{copied.database}" TEMPLATE "{source.database}"'))
        return copied.render_as_string(hide_password=False)

    yield copy
    for copied in made:
        with _server(copied) as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{copied.database}" WITH (FORCE)'))


def _fill(folder: Path, leave: int) -> None:
    """Take all but ``leave`` bytes of the file system holding ``folder``."""
    free = shutil.disk_usage(folder).free
    with open(folder / "filler", "wb") as f:
        f.write(b"\0" * max(free - leave, 0))


def assert_stopped(done, named: str, words: tuple[str, ...]) -> None:
    """Exit 5 and one message, naming the store (``named``) and saying why (one of ``words``)."""
    err = " ".join(done.stderr.split())
    print(f"exit {done.returncode}: {err[-600:]}")            # docs/reliability.md quotes these (pytest -s)
    assert done.returncode == 5, err[-1500:]
    assert "Traceback" not in done.stderr and "internal error" not in err, err[-1500:]
    assert err.count("cannot write the store:") == 1 and named in err, err[-1500:]
    assert any(w in err.partition("cannot write the store:")[2] for w in words), err[-1500:]


@STAGES
@pytest.mark.parametrize("how", DISK_FULL)
def test_disk_full_stops_the_stage_with_a_clear_error_and_writes_nothing(stage, how, request, tmp_path, copy_store):
    tmpfs = request.getfixturevalue("tmpfs") if how == "tmpfs" else None
    data = (tmpfs or tmp_path) / "data"
    night = stage(data, f"sqlite:///{data / 'rackqc.sqlite'}", tmp_path, copy_store)
    night.prepare()
    if tmpfs:
        _fill(tmpfs, leave=SHM + ROOM)
    assert_stopped(night.run(fsize=None if tmpfs else ROOM), str(data), FULL)   # rlimit: per file
    night.assert_untouched()
    if tmpfs:                                          # room again: the next night finishes what waited
        (tmpfs / "filler").unlink()
    night.assert_rerun()


@STAGES
@pytest.mark.skipif(not ROOT, reason="a read-only mount needs root (and chmod does not stop root)")
def test_read_only_sqlite_store_stops_the_stage_with_a_clear_error_and_writes_nothing(stage, tmpfs, tmp_path,
                                                                                      copy_store):
    data = tmpfs / "data"
    night = stage(data, f"sqlite:///{data / 'rackqc.sqlite'}", tmp_path, copy_store)
    night.prepare()
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    done = night.run()
    # SQLite in WAL mode cannot even be read on a read-only mount (no -shm file): look after remounting.
    subprocess.run(["mount", "-o", "remount,rw", str(tmpfs)], check=True)
    assert_stopped(done, str(data), ("read-only file system",))
    night.assert_untouched()
    night.assert_rerun()


@STAGES
@pytest.mark.parametrize("db_url", [pytest.param("postgres", marks=pytest.mark.postgres)], indirect=True)
def test_read_only_postgres_store_stops_the_stage_with_a_clear_error_and_writes_nothing(stage, db_url, tmp_path,
                                                                                        copy_store):
    night = stage(tmp_path / "data", db_url, tmp_path, copy_store)
    night.prepare()
    _read_only(db_url, "on")
    assert_stopped(night.run(), make_url(db_url).database, ("the database is read-only",))
    night.assert_untouched()
    _read_only(db_url, "off")
    night.assert_rerun()


def _read_only(url: str, on: str) -> None:
    with _server(url) as conn:
        conn.execute(text(f'ALTER DATABASE "{make_url(url).database}" SET default_transaction_read_only = {on}'))


@pytest.mark.skipif(not ROOT, reason="a tmpfs to fill needs root")
def test_disk_full_while_computing_keeps_every_gear_set_whole(tmpfs, tmp_path):
    data, inbox = tmpfs / "data", tmp_path / "inbox"
    url = f"sqlite:///{data / 'rackqc.sqlite'}"
    copy_in(EXAMPLES, inbox)
    assert ingest(inbox, data, url).returncode == 0
    _fill(tmpfs, leave=512 * 1024)     # room for a few prediction files, not for 8 (LZ4 files: 1 MB holds all 8)
    assert_stopped(rackqc(["compute"], data, url), str(data), ("no space left",))
    stored = _predictions(url)
    # Whole gear sets or nothing: both runs of a predicted gear set, every file named by a row, no orphan.
    assert all(n == 2 for n in Counter(serial for serial, _ in stored).values()), stored
    assert set(parquet_files(data / "series" / "predictions")) == {p.removeprefix("predictions/") for _, p in stored}
    (tmpfs / "filler").unlink()
    again = rackqc(["compute"], data, url)
    assert again.returncode == 0, again.stderr[-1500:]
    assert len(_predictions(url)) == len(BENCH)


def _predictions(url: str) -> list[tuple[str, str]]:
    engine = create_engine(url)
    with engine.connect() as conn:
        rows = conn.execute(text("SELECT gear_set_serial, series_path FROM predictions WHERE status = 'ok'")).all()
    engine.dispose()
    return [tuple(r) for r in rows]
