"""What is in the inbox: each plant file, which reader it needs, and its companions.

Which reader a file needs, its processing order and its companions come from the
reader registry (:mod:`rackqc.pipeline.ingest.readers`). The walk never follows a
symbolic link and never opens anything but a regular file: a link or a special
file (FIFO, socket, device) is an item that is refused unread (``refused`` says
why), unless configuration asks for a link's bytes to be copied in its place
(:func:`materialise_links`).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from rackqc.pipeline.ingest.readers import registry

#: Order of files no reader claims: after every reader's files.
UNKNOWN_ORDER = 1 << 30


@dataclass
class InboxItem:
    """One file to ingest; ``companions`` are archived or quarantined with it."""

    path: Path
    kind: str | None                   # None: no reader knows this file
    companions: list[Path] = field(default_factory=list)
    refused: str | None = None         # why the entry is not read: a symbolic link, a special file
    seen: tuple = ()                   # (size, mtime_ns) of it and its companions when found settled


def kind_of(path: Path) -> str | None:
    reader = registry().for_name(path.name)
    return reader.kind if reader else None


def order_of(kind: str | None) -> int:
    return UNKNOWN_ORDER if kind is None else registry().by_kind(kind).order


def companion_owner(path: Path) -> Path | None:
    """The file a companion belongs to (existing or not), or None if ``path`` is no companion."""
    found = registry().owner_ending(path.name)
    if found is None:
        return None
    own, owner = found
    return path.with_name(path.name[: len(path.name) - len(own)] + owner)


def refusal(path: Path) -> str | None:
    """Why the entry at ``path`` is not read (from its lstat only, never opened), or None for a regular file."""
    mode = os.lstat(path).st_mode
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISLNK(mode):
        return "is a symbolic link, which rackqc does not follow"
    return "is a special file (FIFO, socket or device), which rackqc does not open"


def entries(inbox: Path) -> list[Path]:
    """Every visible entry below ``inbox`` but folders, without descending into linked folders."""
    found = []
    for folder, dirs, files in os.walk(inbox, followlinks=False):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        here = Path(folder)
        # A link to a folder is listed among ``dirs`` but never walked: it is an entry to refuse.
        found += [here / d for d in dirs if os.path.islink(here / d)]
        found += [here / f for f in files if not f.startswith(".")]
    return sorted(found)


def scan(inbox: Path) -> tuple[list[InboxItem], list[Path]]:
    """Items to ingest, in processing order, and companions still waiting for their file.

    A waiting companion (a ``_hdr.txt`` whose ``_chr.txt`` has not arrived) stays
    in the inbox: it is not an error, and it must not be lost.
    """
    found = entries(inbox)
    items: dict[Path, InboxItem] = {}
    waiting: list[Path] = []
    for path in found:
        refused = refusal(path)
        if refused is not None:
            items[path] = InboxItem(path, None, refused=refused)
        elif companion_owner(path) is None:
            items[path] = InboxItem(path, kind_of(path))
    for path in found:
        owner = companion_owner(path)
        if owner is None or path in items:
            continue
        if owner in items and items[owner].refused is None:
            items[owner].companions.append(path)
        else:
            waiting.append(path)
    ordered = sorted(items.values(), key=lambda item: (order_of(item.kind), str(item.path)))
    return ordered, waiting


def settled(items: list[InboxItem], settle_s: float, now: float | None = None
            ) -> tuple[list[InboxItem], list[InboxItem]]:
    """``(ready, settling)``: an item is ready when it and its companions were last modified ``settle_s`` ago.

    A file a station is still writing changes its mtime with every write (``cp -p`` and
    rsync set the old mtime only once the bytes are complete): one still changing is
    left for the next run, so half a file is never stored as complete. Each ready item
    remembers its size and mtime (``seen``), checked again once it is hashed
    (:func:`changed_since_seen`). Items of a later processing order than a settling one
    wait with it.
    """
    now = time.time() if now is None else now
    ready, settling = [], []
    for item in items:
        infos = [os.lstat(p) for p in [item.path, *item.companions]]
        item.seen = tuple((i.st_size, i.st_mtime_ns) for i in infos)
        (ready if now - max(i.st_mtime for i in infos) >= settle_s else settling).append(item)
    # A product file still arriving holds back the reports and runs checked against it: read
    # now, they would be quarantined for a product that is a few seconds from the store.
    first_waiting = min((order_of(item.kind) for item in settling), default=UNKNOWN_ORDER + 1)
    held = [item for item in ready if order_of(item.kind) > first_waiting]
    return [item for item in ready if order_of(item.kind) <= first_waiting], settling + held


def changed_since_seen(item: InboxItem) -> bool:
    """Whether the item's size or mtime changed since :func:`settled` looked (a write during the hash)."""
    return item.seen != tuple((i.st_size, i.st_mtime_ns) for i in map(os.lstat, [item.path, *item.companions]))


def sha256_of(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def fingerprint(path: Path) -> str:
    """The sha256 of a regular file's bytes; of a link's or special file's identity otherwise, never read.

    A refused entry still needs a key for the ingest log; its device, inode and link text
    tell two links apart without opening what they point to.
    """
    info = os.lstat(path)
    if stat.S_ISREG(info.st_mode):
        return sha256_of(path)
    target = os.readlink(path) if stat.S_ISLNK(info.st_mode) else ""
    return hashlib.sha256(f"unread\0{info.st_dev}\0{info.st_ino}\0{info.st_mode}\0{target}".encode()).hexdigest()


def materialise_links(inbox: Path) -> list[Path]:
    """Replace every link to a regular file below ``inbox`` by a copy of its bytes; returns those replaced.

    Configuration ``symlinks = "copy"`` (rackqc.config): the archive then keeps the bytes,
    not a link whose target may change. Links to folders, dangling links and special
    files are left for the scan to refuse.
    """
    replaced = []
    for path in entries(inbox):
        if not (path.is_symlink() and path.is_file()):
            continue
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".link-", delete=False) as copy, \
                open(path, "rb") as source:
            shutil.copyfileobj(source, copy)
        os.replace(copy.name, path)          # the link goes, the bytes stay, in one rename
        replaced.append(path)
    return replaced
