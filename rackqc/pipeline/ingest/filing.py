"""Where a plant file goes after ingestion: archive or quarantine, never deleted.

Filing never reads a link's target: names are compared by :func:`fingerprint`
(a regular file's sha256, a link's identity) and links are moved, not followed.
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from rackqc.pipeline.ingest.inbox import InboxItem, companion_owner, fingerprint
from rackqc.pipeline.ingest.readers import registry

#: Longest file name in bytes on the file systems rackqc runs on (ext4, XFS, tmpfs, NTFS via CIFS).
NAME_MAX = 255
#: What a quarantined file's error file adds to its name.
ERROR_SUFFIX = ".error.txt"
#: What filing may add to a name: the error file's suffix and, for a name taken by another file, ``.<sha8>``.
_ROOM = len(ERROR_SUFFIX) + 9


@dataclass(frozen=True)
class Destinations:
    """Where files go after ingestion; both folders are configuration (rackqc.config)."""

    archive: Path
    quarantine: Path


def destination(path: Path, inbox: Path, folder: Path, sha: str) -> Path:
    """Same relative path as in the inbox; a different file already there keeps its name."""
    target = folder / path.relative_to(inbox)
    target = target.with_name(short_name(target.name))
    if os.path.lexists(target) and fingerprint(target) != sha:
        target = target.with_name(tagged(target.name, sha[:8]))
    return target


def tagged(name: str, tag: str) -> str:
    """``name`` with ``.tag`` before its reader's ending: another file's name taken, ours keeps its reader."""
    ending = _ending(name)
    return f"{name[: len(name) - len(ending)]}.{tag}{ending}"


def short_name(name: str) -> str:
    """``name``, or if filing could take it past :data:`NAME_MAX` bytes, a shorter one, the same every time.

    The reader's ending is kept (a quarantined file moved back is read by the same reader)
    and the cut stem gets ``~`` and 8 hex digits of the whole stem's sha256, so two long names
    stay apart and a file and its companions (same stem) keep matching names. The full
    name stays in the ingest log.
    """
    if len(name.encode()) + _ROOM <= NAME_MAX:
        return name
    ending = _ending(name)
    stem = name[: len(name) - len(ending)]
    keep = NAME_MAX - _ROOM - len(ending.encode()) - 9
    cut = stem.encode()[:keep].decode("utf-8", errors="ignore")      # never half a multi-byte character
    return f"{cut}~{hashlib.sha256(stem.encode()).hexdigest()[:8]}{ending}"


def _ending(name: str) -> str:
    """The ending a reader claims (or its companions' ending) as in ``name``; else its short suffix."""
    lower = name.lower()
    claimed = [e for r in registry().readers for e in (*r.endings, *r.companions) if lower.endswith(e)]
    if claimed:
        return name[len(name) - max(map(len, claimed)):]
    suffix = Path(name).suffix
    return suffix if len(suffix) <= 16 else ""


def move(item: InboxItem, inbox: Path, folder: Path, target: Path | None = None) -> Path:
    """Move a file and its companions; returns where the file went.

    A rename within one file system, so never half a file; and never over a different
    file that another ingester put there first (it keeps its name, ours gets its hash).
    """
    target = target or destination(item.path, inbox, folder, fingerprint(item.path))
    placed = target
    for path in [item.path, *item.companions]:
        goal = target if path == item.path else target.with_name(short_name(path.name))
        goal.parent.mkdir(parents=True, exist_ok=True)
        goal = _place(path, goal)
        placed = goal if path == item.path else placed
    return placed


def _place(path: Path, goal: Path) -> Path:
    """Rename ``path`` to ``goal`` unless a different file is there; then to ``goal`` with its hash."""
    try:
        # Fails if ``goal`` exists: an atomic claim of the name. A link is linked itself, never its target.
        os.link(path, goal, follow_symlinks=False)
    except FileExistsError:
        sha = fingerprint(path)
        # The same content filed already (by another line, or this very inode by a run killed
        # between link and unlink): the inbox copy is redundant.
        if fingerprint(goal) == sha:
            os.unlink(path)
            return goal
        return _place(path, goal.with_name(tagged(goal.name, sha[:8])))
    except OSError as exc:
        if exc.errno not in (errno.EXDEV, errno.EPERM, errno.EOPNOTSUPP, errno.EMLINK):
            raise
        shutil.move(str(path), str(goal))   # another file system, or no hard links: copy and remove
        return goal
    os.unlink(path)
    return goal


def settle_waiting(waiting: list[Path], inbox: Path, dest: Destinations) -> list[Path]:
    """Companions whose file was filed by a run killed mid-move join it; others keep waiting."""
    still = []
    for path in waiting:
        owner = companion_owner(path)
        for folder in (dest.archive, dest.quarantine):
            home = folder / owner.relative_to(inbox)
            home = home.with_name(short_name(home.name))
            if home.exists():
                shutil.move(str(path), str(home.with_name(short_name(path.name))))
                break
        else:
            still.append(path)
    return still
