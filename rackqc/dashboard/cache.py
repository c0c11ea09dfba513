"""Server-side caches on disk (diskcache): per session for what a user computed, and the
background-callback results, so nothing lives in a module-level dict and several
worker processes share one cache. Background callbacks run in threads (ThreadJobManager).
"""

from __future__ import annotations

import itertools
import os
import threading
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


class ThreadJobManager(DiskcacheManager):
    """Dash's DiskcacheManager with each background job in a thread of the server's own process,
    at :data:`BACKGROUND_NICE`, never a forked process.

    Dash's manager forks a process per job from the threaded server; a fork taken while another
    request thread holds a lock (SQLite's, the session cache's) leaves the child waiting on it for
    good: benchmarks/bench_dashboard.py hung once for 8 minutes in one. A thread shares the
    server's connections and caches instead, and Linux keeps a nice value per thread, so the job
    still yields to the requests users wait for. The results still go through the diskcache.

    A thread cannot be killed: a job whose page was left (Dash "terminates" it) runs to its end and
    its result expires unread; the jobs are the page's fits and the day's ladder, seconds to minutes.
    """

    def __init__(self, cache):
        super().__init__(cache)
        self._threads: dict[int, threading.Thread] = {}
        self._next_job = itertools.count(1)
        self._lock = threading.Lock()

    def call_job_fn(self, key, job_fn, args, context):
        expire = self.expire if self.expire is not None or self.cache_by is not None else self.UNCACHED_RESULT_EXPIRE

        def run():
            lower_thread_priority(BACKGROUND_NICE)
            job_fn(key, self._make_progress_key(key), args, context, expire=expire)

        thread = threading.Thread(target=run, name=f"rackqc-background-{key[:12]}", daemon=True)
        with self._lock:
            job = next(self._next_job)
            self._threads[job] = thread
        thread.start()
        return job

    def job_running(self, job) -> bool:
        thread = self._threads.get(int(job)) if job is not None else None
        return thread is not None and thread.is_alive()

    def terminate_job(self, job) -> None:
        # Forget it: its result (if it ever comes) is never read and expires.
        if job is not None:
            with self._lock:
                self._threads.pop(int(job), None)

    def terminate_unhealthy_job(self, job) -> bool:
        if job is not None and int(job) in self._threads and not self.job_running(job):
            self.terminate_job(job)
            return True
        return False


def lower_thread_priority(by: int) -> None:
    """Raise the calling thread's nice value by ``by`` (Linux: per thread; capped at 19)."""
    tid = threading.get_native_id()
    os.setpriority(os.PRIO_PROCESS, tid, min(os.getpriority(os.PRIO_PROCESS, tid) + by, 19))


def background_manager(directory: str | Path) -> DiskcacheManager:
    return ThreadJobManager(diskcache.Cache(str(Path(directory) / "background")))
