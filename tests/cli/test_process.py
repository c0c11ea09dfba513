"""The ``rackqc`` process's end (rackqc.cli.process): the exit status, the console and the exit
handlers survive skipping the module teardown, and a running worker thread is waited for."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from rackqc.cli.process import YOUNG_THRESHOLD


def ended_by_leave(body: str, tmp_path) -> subprocess.CompletedProcess:
    """A fresh interpreter that runs ``body`` and then ``process.leave(3)``, its output piped."""
    script = textwrap.dedent(f"""
        import atexit, pathlib, threading, time
        from rackqc.cli import process
        out = pathlib.Path({str(tmp_path)!r})
        process.start()
        {body}
        process.leave(3)
    """)
    # Buffered as a terminal-less process is by default, so that an unflushed line would be lost.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=env)


def test_leave_keeps_the_status_the_unflushed_output_and_the_exit_handlers(tmp_path):
    done = ended_by_leave("""
        import gc
        print("young threshold", gc.get_threshold()[0], end="")       # no newline: still in the buffer
        atexit.register(lambda: (out / "handler-ran").write_text("yes"))
    """, tmp_path)
    assert done.returncode == 3, done.stderr
    assert done.stdout == f"young threshold {YOUNG_THRESHOLD}"
    assert (tmp_path / "handler-ran").read_text() == "yes"


def test_leave_waits_for_a_worker_thread_as_python_does(tmp_path):
    done = ended_by_leave("""
        threading.Thread(target=lambda: (time.sleep(0.5), (out / "worker-done").write_text("yes"))).start()
    """, tmp_path)
    assert done.returncode == 3, done.stderr
    assert (tmp_path / "worker-done").read_text() == "yes"     # os._exit would have killed it


def test_leave_exits_as_python_does_under_a_profiler(tmp_path):
    """``python -m cProfile -m rackqc.cli ...`` must still write its statistics at exit."""
    script = tmp_path / "leave.py"
    script.write_text("from rackqc.cli import process\nprocess.leave(0)\n", encoding="utf-8")
    stats = tmp_path / "leave.prof"
    done = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(stats), str(script)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert stats.stat().st_size > 0
