"""Where a batch's independent tasks run: a process pool here, or a Dask cluster.

The compute and diagnosis stages hand a function and its tasks to
:func:`executor` and take the results back as they finish, whichever of the two
runs them, then write them from this process alone (one SQL writer). A task
function must be importable by name (the pool and Dask pickle it by reference)
and open what it reads once per worker process, read-only.

A Dask cluster is an address (``tcp://scheduler:8786``) or ``local`` for a
:class:`~distributed.LocalCluster` of single-threaded worker processes on this
machine. Its workers read the store at the same database URL and data folder as
this process, so on other machines they must see the same paths (docs/performance.md,
"Compute and diagnosis on Dask").
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from functools import cache
from itertools import islice

from threadpoolctl import threadpool_limits

from rackqc.pipeline.orphans import exit_with_this_process

#: ``--dask local``: a LocalCluster on this machine instead of a scheduler's address.
LOCAL = "local"
#: Seconds to reach a scheduler and for it to have a worker: an address that answers
#: nothing fails the batch in this time instead of waiting for it.
CONNECT_TIMEOUT_S = 10.0


class ClusterUnavailable(RuntimeError):
    """The Dask cluster asked for cannot be reached, or has no worker."""


class Pool:
    """A process pool of ``workers`` processes, or the Dask cluster behind ``client``."""

    def __init__(self, workers: int, processes: ProcessPoolExecutor | None = None, client=None):
        self.workers = workers
        self._processes = processes
        self._client = client
        self._futures: list = []

    def unordered(self, fn: Callable, items: Sequence, *args) -> Iterator:
        """``fn(item, *args)`` of every item, in the order they finish; the first failure is raised."""
        if self._client is None:
            futures = [self._processes.submit(_in_worker, fn, item, *args) for item in items]
            done = as_completed(futures)
        else:
            from distributed import as_completed as dask_completed

            # Keys named after the task function (the scheduler's task stream shows them), one a task.
            batch = uuid.uuid4().hex
            keys = [f"{fn.__name__}-{batch}-{i}" for i in range(len(items))]
            futures = self._client.map(_in_worker, [fn] * len(items), items, *([arg] * len(items) for arg in args),
                                       key=keys)
            done = dask_completed(futures, loop=self._client.loop)
        self._futures.extend(futures)
        for future in done:
            yield future.result()

    def cancel(self) -> None:
        """Drop the tasks not yet run, so a failed batch does not wait for the rest of them."""
        for future in self._futures:
            future.cancel()


#: glibc malloc in a worker: blocks below this many bytes come from the heap (default 128 kB, then
#: raised by glibc only as large blocks are freed), and up to the second figure of free heap is kept.
MALLOC_MMAP_THRESHOLD_BYTES = 32 * 2 ** 20
MALLOC_TRIM_THRESHOLD_BYTES = 64 * 2 ** 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3        # mallopt's parameter numbers (malloc.h)


def _in_worker(fn: Callable, item, *args):
    _one_blas_thread()
    malloc_thresholds()
    return fn(item, *args)


@cache
def _one_blas_thread() -> None:
    # Whatever started the worker process: the workers already fill the cores, and a fit's last
    # digits depend on BLAS's thread count, which would make the pool's results differ from Dask's.
    threadpool_limits(1)


@cache
def malloc_thresholds() -> bool:
    """Raise glibc's mmap and trim thresholds in this process, once (False: not glibc, left as it is).

    A fresh worker hands every numpy temporary above 128 kB (one 6,000-sample block of a diagnosis,
    a model's stroke arrays) back to the system when it is freed and faults it in again the next
    time: measured at 3-6 % of a diagnosis' CPU (docs/performance.md, "Diagnosis"). mallopt here
    rather than MALLOC_*_ environment variables: glibc reads those when a process starts, and the
    forkserver the workers fork from may have been started by an earlier stage."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MALLOC_MMAP_THRESHOLD_BYTES)) and \
        bool(mallopt(_M_TRIM_THRESHOLD, MALLOC_TRIM_THRESHOLD_BYTES))


@contextmanager
def executor(workers: int, dask: str | None = None, preload: Iterable[str] = ()) -> Iterator[Pool]:
    """A :class:`Pool`: ``workers`` processes here, or the cluster ``dask`` names.

    For ``dask="local"`` ``workers`` is the LocalCluster's worker count; for an address it is
    ignored (the cluster has the workers it has). ``preload``: modules the pool's processes
    import once, before their first task. Raises :class:`ClusterUnavailable`.
    """
    with (process_pool(workers, preload) if dask is None else _dask_client(dask, workers)) as backend:
        pool = Pool(workers, processes=backend) if dask is None else \
            Pool(len(backend.scheduler_info()["workers"]), client=backend)
        try:
            yield pool
        finally:
            pool.cancel()


def process_pool(workers: int, preload: Iterable[str]) -> ProcessPoolExecutor:
    """``workers`` processes that import ``preload`` once and exit when this process ends, killed or not."""
    # forkserver: workers fork from a clean server, not from this process, so they inherit no open
    # connection and no lock a thread (pyarrow's, a progress bar's) held; a forked child of a process
    # whose pyarrow thread pools are running can deadlock (seen in ingestion).
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(preload))
    initializer, initargs = exit_with_this_process()
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=initializer, initargs=initargs)


def windowed_map(pool, fn: Callable, items: Iterable, window: int, chunksize: int = 1) -> Iterator:
    """``pool.map(fn, items)`` in order, submitted ``window`` items at a time, the next window
    before the current one is taken: ``Executor.map`` submits every item at once, so a consumer
    slower than the workers (ingest's one database writer) would hold every result until the
    end, 12 kB a file (879 MB for a 20,000-gear-set night); here at most two windows."""
    items = iter(items)
    current = pool.map(fn, list(islice(items, window)), chunksize=chunksize)
    while ahead := list(islice(items, window)):
        following = pool.map(fn, ahead, chunksize=chunksize)
        yield from current
        current = following
    yield from current


def worker_count(workers: int | None, tasks: int, pool_from: int, dask: str | None) -> int:
    """``workers`` if given, else one per core from ``pool_from`` tasks (a pool's start costs more
    than a second core saves on fewer) or for a cluster to start, else 1: this process alone."""
    if workers is not None:
        return workers
    return (os.cpu_count() or 1) if tasks >= pool_from or dask else 1


def local_cluster(workers: int):
    """``--dask local``: a LocalCluster of ``workers`` processes of one thread (the models are numpy
    loops holding the GIL between calls), without its web dashboard."""
    import dask
    from distributed import LocalCluster

    # Dask's nanny starts its workers with MALLOC_TRIM_THRESHOLD_=65536, so glibc hands memory back
    # on every large free: the multibody model's numpy temporaries then cost 1.7x the CPU (measured).
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)


@contextmanager
def _dask_client(address: str, workers: int):
    from distributed import Client

    if address == LOCAL:
        with local_cluster(workers) as cluster, Client(cluster, set_as_default=False) as client:
            yield client
        return
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except Exception as exc:  # noqa: BLE001 - whatever the address answers, the message is the same
        raise ClusterUnavailable(f"cannot reach the Dask scheduler at {address!r} within {CONNECT_TIMEOUT_S:g} s: "
                                 f"{type(exc).__name__}: {exc} (start one with `dask scheduler`, or give "
                                 f"--dask {LOCAL} for a cluster on this machine)") from exc
    try:
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError as exc:
            raise ClusterUnavailable(f"the Dask scheduler at {address!r} has no worker after "
                                     f"{CONNECT_TIMEOUT_S:g} s (start some with `dask worker {address}`)") from exc
        yield client
    finally:
        client.close()
