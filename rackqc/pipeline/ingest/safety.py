"""What keeps an ingester from harming its own store: no store inside the inbox, one ingester per inbox."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from rackqc.pipeline.faults import InboxRefused

#: The lock file in the inbox (hidden: the scan skips names starting with a dot).
LOCK_NAME = ".rackqc-ingest.lock"


def refuse_store_inside(inbox: Path, store_paths: Iterable[Path]) -> None:
    """Raise :class:`InboxRefused` if any of ``store_paths`` (data folder parts, the SQLite file) is inside ``inbox``.

    Both sides are resolved, so a data folder reached through a symbolic link into the
    inbox is refused as well: otherwise the store's own files would be read as plant
    files and moved to quarantine (issue 16, item 1).
    """
    root = Path(inbox).resolve()
    for path in store_paths:
        where = Path(path).resolve()
        if where == root or root in where.parents:
            raise InboxRefused(
                f"{inbox}: the store's {path} is inside the inbox (resolved: {where}); rackqc would ingest "
                f"its own store. Nothing was read or moved (expected a data folder and database outside the "
                f"inbox: --data, RACKQC_DATA or data_dir in rackqc.toml)")


@contextmanager
def inbox_lock(inbox: Path) -> Iterator[None]:
    """Hold the inbox for this ingester; :class:`InboxRefused` if another one holds it.

    An exclusive ``flock`` on a hidden file in the inbox, released by the kernel when the
    process ends (also by ``kill -9``), as PostgreSQL's advisory locks are at the end of a
    session: a killed ingester never leaves the inbox locked. Ingesters of different
    inboxes do not wait for each other. The file is removed on release, so the inbox is
    left as empty as the plant left it.
    """
    path = Path(inbox) / LOCK_NAME
    fd = _locked(path, inbox)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.unlink(path)              # still holding the lock: a waiting opener sees its file gone and retries
        os.close(fd)


def _locked(path: Path, inbox: Path) -> int:
    """A descriptor of the lock file, locked; retried while the file it locked was removed meanwhile."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise InboxRefused(f"{inbox}: another rackqc ingester is working on this inbox (pid {holder}); "
                               f"nothing was read or moved (expected one ingester per inbox: run again "
                               f"when it has finished)") from None
        try:
            if os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)                 # the holder removed this file as we locked it: lock the new one
