"""Background callbacks run in processes of lower priority than the server's request threads."""

from __future__ import annotations

import os
import time

from rackqc.dashboard.cache import BACKGROUND_NICE, background_manager


def test_a_background_job_runs_at_lower_priority(tmp_path):
    manager = background_manager(tmp_path)
    job = manager.make_job_fn(lambda: os.nice(0), progress=False)
    pid = manager.call_job_fn("result", job, [], {})
    deadline = time.monotonic() + 30
    while not manager.result_ready("result") and time.monotonic() < deadline:
        time.sleep(0.05)
    assert pid != os.getpid()
    # The job's process was lowered; this (the server's) process was left as it was.
    assert manager.handle.get("result") == min(os.nice(0) + BACKGROUND_NICE, 19) > os.nice(0)
