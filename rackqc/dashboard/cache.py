"""Server-side caches on disk (diskcache): per session for what a user computed, and the
background-callback results, so nothing lives in a module-level dict and several
worker processes share one cache.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Hashable, TypeVar

import diskcache
from dash import DiskcacheManager

T = TypeVar("T")
#: A session's entries outlive a coffee break, not a shift.
SESSION_EXPIRE_S = 2 * 3600
SIZE_LIMIT_BYTES = 2 * 1024 ** 3
#: Niceness of a background callback's process: the page a user waits for, and other users'
#: requests, come before a fit that was started after its page was already drawn.
BACKGROUND_NICE = 10
_MISSING = object()


class SessionCache:
    """Values keyed by (session id, key), computed once per session and kept on disk."""

    def __init__(self, directory: str | Path, expire_s: float = SESSION_EXPIRE_S):
        self.cache = diskcache.Cache(str(Path(directory) / "sessions"), size_limit=SIZE_LIMIT_BYTES)
        self.expire_s = expire_s

    def get(self, session: str | None, key: Hashable, compute: Callable[[], T]) -> T:
        full = (session or "-", key)
        value = self.cache.get(full, default=_MISSING)
        if value is _MISSING:
            value = compute()
            self.put(session, key, value)
        return value

    def put(self, session: str | None, key: Hashable, value) -> None:
        self.cache.set((session or "-", key), value, expire=self.expire_s)

    def peek(self, session: str | None, key: Hashable, default=None):
        return self.cache.get((session or "-", key), default=default)


class LowPriorityManager(DiskcacheManager):
    """Dash's DiskcacheManager, its job processes run at :data:`BACKGROUND_NICE`.

    Each background callback runs in a process of its own, so lowering that process's
    priority leaves the server's threads (and, on one machine, the browser) theirs.
    """

    def make_job_fn(self, fn, progress, key=None):
        job = super().make_job_fn(fn, progress, key)

        def low_priority_job(*args, **kwargs):
            os.nice(BACKGROUND_NICE)
            return job(*args, **kwargs)

        return low_priority_job


def background_manager(directory: str | Path) -> DiskcacheManager:
    return LowPriorityManager(diskcache.Cache(str(Path(directory) / "background")))
