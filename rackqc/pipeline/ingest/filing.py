"""Where a plant file goes after ingestion: archive or quarantine, never deleted."""

from __future__ import annotations

import errno
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from rackqc.pipeline.ingest.inbox import InboxItem, companion_owner, sha256_of


@dataclass(frozen=True)
class Destinations:
    """Where files go after ingestion; both folders are configuration (rackqc.config)."""

    archive: Path
    quarantine: Path


def destination(path: Path, inbox: Path, folder: Path, sha: str) -> Path:
    """Same relative path as in the inbox; a different file already there keeps its name."""
    target = folder / path.relative_to(inbox)
    if target.exists() and sha256_of(target) != sha:
        target = target.with_name(f"{target.stem}.{sha[:8]}{target.suffix}")
    return target


def move(item: InboxItem, inbox: Path, folder: Path, target: Path | None = None) -> Path:
    """Move a file and its companions; returns where the file went.

    A rename within one file system, so never half a file; and never over a different
    file that another ingester put there first (it keeps its name, ours gets its hash).
    """
    target = target or destination(item.path, inbox, folder, sha256_of(item.path))
    placed = target
    for path in [item.path, *item.companions]:
        goal = target if path == item.path else target.with_name(path.name)
        goal.parent.mkdir(parents=True, exist_ok=True)
        goal = _place(path, goal)
        placed = goal if path == item.path else placed
    return placed


def _place(path: Path, goal: Path) -> Path:
    """Rename ``path`` to ``goal`` unless a different file is there; then to ``goal`` with its hash."""
    try:
        os.link(path, goal)              # fails if ``goal`` exists: an atomic claim of the name
    except FileExistsError:
        sha = sha256_of(path)
        # The same content filed already (by another line, or this very inode by a run killed
        # between link and unlink): the inbox copy is redundant.
        if sha256_of(goal) == sha:
            os.unlink(path)
            return goal
        return _place(path, goal.with_name(f"{goal.stem}.{sha[:8]}{goal.suffix}"))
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
            if home.exists():
                shutil.move(str(path), str(home.with_name(path.name)))
                break
        else:
            still.append(path)
    return still
