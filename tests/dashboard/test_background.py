"""Background callbacks run in threads of the server's process (never forked), at lower priority."""

from __future__ import annotations

import os
import threading
import time

from rackqc.dashboard.cache import BACKGROUND_NICE, background_manager


def _priority() -> int:
    return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())


def _finish(manager, key: str) -> None:
    deadline = time.monotonic() + 30
    while not manager.result_ready(key) and time.monotonic() < deadline:
        time.sleep(0.02)


def test_a_background_job_runs_in_a_thread_of_this_process_at_lower_priority(tmp_path):
    manager = background_manager(tmp_path)
    job_fn = manager.make_job_fn(lambda: (os.getpid(), threading.get_ident(), _priority()), progress=False)
    job = manager.call_job_fn("result", job_fn, [], {})
    _finish(manager, "result")
    pid, thread, priority = manager.handle.get("result")
    # No fork: a forked child of the threaded server can inherit a held lock and hang for good.
    assert pid == os.getpid() and thread != threading.get_ident()
    # The job's thread was lowered; this (a request's) thread was left as it was.
    assert priority == min(_priority() + BACKGROUND_NICE, 19) > _priority()
    assert isinstance(job, int)


def test_a_running_job_is_running_until_its_result_is_read(tmp_path):
    manager = background_manager(tmp_path)
    release = threading.Event()
    job = manager.call_job_fn("slow", manager.make_job_fn(lambda: release.wait(10), progress=False), [], {})
    assert manager.job_running(job) and not manager.result_ready("slow")
    release.set()
    _finish(manager, "slow")
    assert manager.get_result("slow", job) is True
    # Dash "terminates" a job once it has its result: here that only forgets the finished thread.
    assert not manager.job_running(job)
