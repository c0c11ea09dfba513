"""Killed with SIGKILL, ``rackqc ingest`` and ``rackqc compute`` leave no process of theirs running.

Their pool's workers, the fork server they fork from and multiprocessing's
resource tracker used to stay alive for good, reparented to init
(rackqc/pipeline/orphans.py says why); a nightly job killed every night would pile
them up. Each test starts the real command, waits for its pool's workers,
records every descendant, kills the command and waits for all of them to end.
Once the fork server is gone, so is every worker it forked, recorded or not:
each holds the server's "alive" pipe, which it waits to see closed.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from rackqc.pipeline import orphans
from rackqc.pipeline.stages import run_ingest

from computeplant import generated_plant  # noqa: F401 - fixture

pytestmark = pytest.mark.slow

#: Seconds the descendants get to end after the kill (they take well under one).
GRACE_S = 10.0
WORKERS = 2


def rackqc(*args: str) -> list[str]:
    return [sys.executable, "-m", "rackqc.cli", *args]


def pool_workers(root: psutil.Process, tree: list[psutil.Process]) -> int:
    """A process pool's workers: the fork server's children, the grandchildren of ``root``."""
    return sum(p.ppid() != root.pid for p in tree)


def dask_workers(root: psutil.Process, tree: list[psutil.Process]) -> int:
    """A LocalCluster's workers: processes its nannies spawned, children of ``root``."""
    return sum("--multiprocessing-fork" in p.cmdline() for p in tree)


def running(processes: list[psutil.Process]) -> list[psutil.Process]:
    # A zombie has ended; reaping it is its new parent's business (init, or whatever PID 1 is here).
    alive = []
    for process in processes:
        try:
            if process.is_running() and process.status() != psutil.STATUS_ZOMBIE:
                alive.append(process)
        except psutil.NoSuchProcess:
            pass
    return alive


def assert_killed_leaves_nothing(command: list[str], workers_of, timeout: float = 90) -> None:
    """Start ``command``, SIGKILL it once ``workers_of`` counts WORKERS, and wait for every descendant to end."""
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    root, tree = psutil.Process(proc.pid), []
    try:
        deadline = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                tree = root.children(recursive=True)
                if workers_of(root, tree) >= WORKERS:
                    break
            except psutil.NoSuchProcess:    # one ended while being looked at
                pass
            time.sleep(0.005)
        assert proc.poll() is None, f"{command[3]} finished before its {WORKERS} workers were seen: give it more work"
        assert workers_of(root, tree) >= WORKERS, f"no {WORKERS} workers within {timeout:g} s: {tree}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        killed = time.monotonic()
        while running(tree) and time.monotonic() < killed + GRACE_S:
            time.sleep(0.05)
        left = running(tree)
        assert not left, f"alive {GRACE_S:g} s after the kill: {[(p.pid, p.ppid(), p.cmdline()[-1][:60]) for p in left]}"
        shown = " ".join(Path(a).name if "/" in a else a for a in command[3:])   # docs/reliability.md quotes it (-s)
        print(f"rackqc {shown}: {len(tree)} descendants ended {time.monotonic() - killed:.2f} s after the kill")
    finally:
        for process in running(tree):    # a failed run must not leave them behind either
            process.kill()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_killed_ingest_leaves_no_worker_fork_server_or_tracker(generated_plant, tmp_path):  # noqa: F811
    inbox = shutil.copytree(generated_plant / "inbox", tmp_path / "inbox")   # 20 files: ingestion's pool
    assert_killed_leaves_nothing(rackqc("ingest", str(inbox), "--data", str(tmp_path / "data")), pool_workers)


@pytest.fixture
def ingested(generated_plant, tmp_path) -> Path:  # noqa: F811
    """A data folder holding the plant, nothing predicted yet."""
    inbox, data = Path(shutil.copytree(generated_plant / "inbox", tmp_path / "inbox")), tmp_path / "data"
    assert run_ingest(inbox, data, None, workers=1).exit_code == 0
    return data


@pytest.mark.parametrize("where, workers_of", [([], pool_workers), (["--dask", "local"], dask_workers)],
                         ids=["process-pool", "dask-local"])
def test_killed_compute_leaves_no_worker(ingested, where, workers_of):
    # The LocalCluster's workers end by themselves (distributed watches its nannies' pipe);
    # checked here so that they keep doing so.
    command = rackqc("compute", "--data", str(ingested), "--workers", str(WORKERS), *where)
    assert_killed_leaves_nothing(command, workers_of)


def test_without_pidfd_a_worker_waits_for_its_starter_by_polling_and_no_longer():
    # The fallback for kernels before 5.3, on a real process standing in for the starter.
    starter = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    watch = orphans._received(starter.pid, None)          # as a worker receives it where there is no pidfd
    waiting = threading.Thread(target=watch.wait, daemon=True)
    waiting.start()
    waiting.join(2 * orphans.POLL_S)
    assert waiting.is_alive()
    starter.stdin.close()
    starter.wait()
    waiting.join(3 * orphans.POLL_S)
    assert not waiting.is_alive()
