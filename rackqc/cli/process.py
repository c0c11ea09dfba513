"""The ``rackqc`` process's start and end: what a command line that answers in under 2 s needs.

A command such as ``rackqc diagnose --serial S`` spends most of its time importing numpy, scipy,
pandas and SQLAlchemy, and then tearing all of it down again at exit (issue 18: the answer under 2 s
on a year's store). Two things CPython does by default cost time and buy nothing in a process that
exits after one command:

- **The cyclic garbage collector during imports.** Every 700 new container objects CPython runs a
  young-generation collection, and every tenth of those a scan of older objects; importing scipy
  creates hundreds of thousands of objects (functions, classes, docstrings), none of them garbage.
  :func:`start` raises the young generation's threshold to :data:`YOUNG_THRESHOLD`: cycles are still
  collected, a hundred times less often, which a long command (the nightly job) does not notice in its
  memory (its arrays are not cycles; ``bench_nightly.py`` reports the peak).
- **Tearing down every module at exit.** After the exit handlers, CPython clears every imported
  module's namespace and collects what that frees, 0.1–0.3 s after a diagnosis. :func:`leave` runs
  the exit handlers (``atexit``: temporary folders, logging, Dask), flushes the console and then ends
  the process with ``os._exit``, so the operating system frees the memory at once. It does so only
  when no other non-daemon thread is alive (a thread pool's workers, the dashboard's server) and no
  profiler, coverage tool or debugger is attached (``python -m cProfile -m rackqc.cli`` writes its
  statistics after the command returns): then it exits as Python normally does.

Measured in ``benchmarks/bench_cli.py`` (docs/performance.md, "The command line").
"""

from __future__ import annotations

import atexit
import gc
import os
import sys
import threading
from typing import NoReturn

#: Young generation's collection threshold (CPython's default 700).
YOUNG_THRESHOLD = 70_000


def start() -> None:
    """Before the command runs: collect cycles less often while the libraries are imported."""
    _, middle, old = gc.get_threshold()
    gc.set_threshold(YOUNG_THRESHOLD, middle, old)


def leave(code: int) -> NoReturn:
    """End the process with ``code``: the exit handlers, the console flushed, no module teardown."""
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    if any(t.is_alive() for t in others) or sys.getprofile() or sys.gettrace():
        sys.exit(code)                # as Python exits; a profiler, coverage or debugger writes its results then
    atexit._run_exitfuncs()           # what sys.exit would run first (tempfile, logging, Dask, ...)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (``rackqc list | head``) or a closed stream
            pass
    os._exit(code)
