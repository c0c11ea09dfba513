"""Pool workers that end with the process that started their pool (Linux).

A ``ProcessPoolExecutor`` worker waits for its next task on the call queue, and
holds that queue's write end itself, so it never sees the queue close when the
process that started the pool is killed (SIGKILL runs no shutdown): it waits for
good, reparented to init. Under the forkserver its parent is not even that
process but the fork server, which in turn lives as long as any worker holds its
"alive" pipe. So each worker watches the starting process instead, through a
pidfd that process opened on itself: the pidfd turns readable the instant that
process ends, and a daemon thread blocked on it ends the worker. Once the workers
are gone the fork server sees its alive pipe close and exits, and so does
multiprocessing's resource tracker.

``PR_SET_PDEATHSIG`` would not do: it fires when the *parent thread* ends, and the
workers' parent is the fork server, which outlives us (docs/reliability.md).
"""

from __future__ import annotations

import os
import select
import threading
import time
from functools import cache
from multiprocessing import reduction

#: Seconds between two looks at the starting process where there is no pidfd (Linux < 5.3).
POLL_S = 1.0


def exit_with_this_process() -> tuple:
    """``(initializer, initargs)`` for a pool whose workers exit when this process ends."""
    return _watch, (_Starter(),)


class _Starter:
    """The process starting a pool, as its workers receive it: a pidfd, or its pid where there is none."""

    def __init__(self):
        self.pid = os.getpid()
        self.pidfd = _own_pidfd(self.pid)

    def __reduce__(self):
        # DupFd hands the descriptor itself to the worker (through the fork server's socket), so it
        # names this process even if it has died, and its pid been reused, before the worker starts.
        return _received, (self.pid, None if self.pidfd is None else reduction.DupFd(self.pidfd))

    def wait(self) -> None:
        """Return once the starting process has ended."""
        if self.pidfd is not None:
            select.select([self.pidfd], [], [])
            return
        while _alive(self.pid):
            time.sleep(POLL_S)


def _received(pid: int, fd) -> _Starter:
    starter = _Starter.__new__(_Starter)
    starter.pid, starter.pidfd = pid, None if fd is None else fd.detach()
    return starter


@cache
def _own_pidfd(pid: int) -> int | None:
    # One per process for its lifetime: the pool starts workers on demand, each needs it then.
    # Keyed by pid so that a forked child opens its own rather than use its parent's.
    try:
        return os.pidfd_open(pid)
    except (AttributeError, OSError):    # not Linux, or a kernel before 5.3
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:    # another user's process under the starter's pid, reused
        return False
    return True


def _watch(starter: _Starter) -> None:
    threading.Thread(target=_exit_after, args=(starter,), name="exit-with-starter", daemon=True).start()


def _exit_after(starter: _Starter) -> None:
    starter.wait()
    # Nobody is left to take a result or a clean shutdown; a task cut short is one a killed run
    # leaves anyway, and the next run redoes it.
    os._exit(1)
