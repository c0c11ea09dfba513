"""When the store, not the file, is at fault: a full disk, a read-only file system or database.

A good file must not be quarantined because the disk filled up, nor a night's
work go half-written. :func:`storage_fault` tells such faults from everything
else (errno ENOSPC/EFBIG/EDQUOT/EROFS/EACCES/EPERM, SQLite's "disk is full",
"readonly database" and "disk I/O error", PostgreSQL's disk_full and
read_only_sql_transaction). A stage then stops at once and its transaction
rolls back: ingestion removes the samples of the files it did not commit and
leaves them in the inbox for the next run; compute removes the prediction files
of the gear set it did not commit (rackqc.pipeline.stages wraps each stage).
"""

from __future__ import annotations

import errno
import os
import sqlite3
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.engine import make_url

from rackqc.db import models

_FULL = {errno.ENOSPC: "no space left on the device", errno.EFBIG: "file size limit reached",
         errno.EDQUOT: "disk quota exceeded"}
_READ_ONLY = {errno.EROFS: "read-only file system", errno.EACCES: "permission denied",
              errno.EPERM: "operation not permitted"}
#: PostgreSQL SQLSTATEs: disk_full, insufficient_resources, read_only_sql_transaction.
_PG_STATES = {"53100": "the database server's disk is full", "53000": "the database server is out of resources",
              "25006": "the database is read-only"}
_SQLITE_TEXTS = {"disk is full": "the disk is full", "readonly database": "the database is read-only",
                 "unable to open database file": "the database file cannot be opened for writing",
                 "disk I/O error": "the disk refused a write (a file size limit, a failing disk)"}

#: Exit status of a ``rackqc`` stage stopped by a storage fault (0 ok, 3 files quarantined, 4 predictions failed).
EXIT_STORAGE = 5


class StorageFault(RuntimeError):
    """The store cannot be written; the message names it and what the disk or database said."""

    def __init__(self, reason: str, detail: str, where: str | None = None, then: str | None = None):
        self.reason, self.detail, self.where, self.then = reason, detail, where, then
        super().__init__((f"{where}: " if where else "") + f"cannot write the store: {reason} ({detail})"
                         + (f"; {then}" if then else ""))

    def __reduce__(self):             # raised in ingest worker processes, so it must cross a pickle
        return StorageFault, (self.reason, self.detail, self.where, self.then)

    def at(self, where: str, then: str | None = None) -> StorageFault:
        return self if self.where else StorageFault(self.reason, self.detail, where, then)


def storage_fault(exc: BaseException) -> StorageFault | None:
    """The :class:`StorageFault` ``exc`` (or what caused it) amounts to, else None."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, StorageFault):
            return exc
        if isinstance(exc, OSError) and exc.errno in _FULL | _READ_ONLY:
            reason = (_FULL | _READ_ONLY)[exc.errno]
            return StorageFault(reason, f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc))
        state = getattr(exc, "sqlstate", None)
        if state in _PG_STATES:
            return StorageFault(_PG_STATES[state], str(exc).strip().splitlines()[0])
        if _unreachable(exc):
            return StorageFault("the database cannot be reached", str(exc).strip().splitlines()[0])
        if isinstance(exc, sqlite3.OperationalError):
            reason = next((r for t, r in _SQLITE_TEXTS.items() if t in str(exc)), None)
            if reason:
                return StorageFault(reason, f"SQLite: {exc}")
        exc = getattr(exc, "orig", None) or exc.__cause__ or exc.__context__
    return None


#: What a database driver says when no server answers (psycopg, libpq): no fault of any file.
_UNREACHABLE_TEXTS = ("connection refused", "could not connect", "connection failed", "could not translate host name",
                      "timeout expired", "no route to host", "name or service not known")


def _unreachable(exc: BaseException) -> bool:
    module = type(exc).__module__
    return (type(exc).__name__ == "OperationalError" and module.startswith("psycopg")
            and any(t in str(exc).lower() for t in _UNREACHABLE_TEXTS))


def describe(db_url: str, data_dir: Path) -> str:
    """The store as a message names it: the database (never its password) and the data folder."""
    return f"store {make_url(db_url).render_as_string(hide_password=True)}, data folder {data_dir}"


@contextmanager
def storage_faults(where: str, folder: Path | None = None, then: str | None = None
                   ) -> Iterator[list[Callable[[], None]]]:
    """Turn a storage fault inside the block into :class:`StorageFault` naming ``where``.

    ``folder``: the data folder; on a read-only file system the fault says so (SQLite only
    reports that it cannot open its shared-memory file). ``then``: what becomes of the work
    left undone, for the message. Yields a list to which the block adds clean-ups, run
    (newest first) before the fault is raised.
    """
    cleanups: list[Callable[[], None]] = []
    try:
        yield cleanups
    except Exception as exc:
        fault = storage_fault(exc)
        if fault is None:
            raise
        if isinstance(fault, InboxRefused):
            # Nothing was started: the clean-ups would remove what another ingester of this inbox is writing.
            raise fault from exc
        if folder is not None and _read_only(folder):
            fault = StorageFault("read-only file system", fault.detail)
        for cleanup in reversed(cleanups):
            cleanup()
        raise fault.at(where, then) from exc


def _read_only(folder: Path) -> bool:
    folder = Path(folder)
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)


def remove_unreferenced_predictions(engine, series_root: Path) -> list[Path]:
    """Remove prediction files no prediction row names: those of the gear set a storage fault stopped.

    The compute stage is the only writer below ``predictions/`` (one nightly job per store), and
    it writes a gear set's files before the transaction that names them.
    """
    from rackqc.db.series import PREDICTIONS_DIR

    with engine.connect() as conn:
        named = set(conn.scalars(select(models.Prediction.series_path)))
    removed = []
    for path in (Path(series_root) / PREDICTIONS_DIR).rglob("*.parquet"):
        if not path.name.startswith(".") and str(path.relative_to(series_root)) not in named:
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


class InboxRefused(StorageFault):
    """The ingester will not start on this inbox; nothing was read or moved, the files wait.

    A :class:`StorageFault` so that every caller that already stops cleanly on one (the stages'
    guard, the command line's exit 5) stops on this too, with its message and no traceback.
    """

    def __init__(self, message: str):
        self.message = message
        RuntimeError.__init__(self, message)
        self.reason, self.detail, self.where, self.then = message, "", None, None

    def __reduce__(self):
        return InboxRefused, (self.message,)

    def at(self, where: str, then: str | None = None) -> InboxRefused:
        return self
