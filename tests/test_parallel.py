"""rackqc.pipeline.parallel: windowed_map in order, and never more than two windows handed out; the
workers' malloc thresholds."""

import ctypes
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from rackqc.pipeline.ingest.run import _InProcess
from rackqc.pipeline.parallel import executor, windowed_map


def test_windowed_map_keeps_the_order_and_at_most_two_windows_in_hand():
    drawn = []

    def items():
        for i in range(1000):
            drawn.append(i)
            yield i

    out, ahead = [], []
    with ThreadPoolExecutor(max_workers=3) as pool:
        for value in windowed_map(pool, lambda x: x * x, items(), window=64, chunksize=2):
            out.append(value)
            ahead.append(len(drawn) - len(out))
    assert out == [i * i for i in range(1000)]
    # Executor.map alone would have drawn all 1,000 before the first result.
    assert max(ahead) <= 2 * 64 and ahead[0] == 2 * 64 - 1


def test_windowed_map_runs_in_process_and_on_short_or_empty_input():
    assert list(windowed_map(_InProcess(), str, range(5), window=64)) == ["0", "1", "2", "3", "4"]
    assert list(windowed_map(_InProcess(), str, [], window=64)) == []


class _MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                      "fsmblks", "uordblks", "fordblks", "keepcost")]


def mmapped_blocks_while_holding_1_mb(_item=None) -> int:
    """glibc's count of mmapped blocks gained while a fresh 1 MB numpy array is alive."""
    import numpy as np

    mallinfo2 = ctypes.CDLL(None).mallinfo2
    mallinfo2.restype = _MallInfo2
    before = mallinfo2().hblks
    block = np.ones(2 ** 17)                 # 1 MB: above glibc's default 128 kB mmap threshold
    during = mallinfo2().hblks
    del block
    return during - before


@pytest.mark.skipif(not hasattr(ctypes.CDLL(None), "mallinfo2"), reason="glibc >= 2.33 only")
def test_a_pool_worker_keeps_numpy_temporaries_on_the_heap_a_fresh_process_maps_them():
    # A fresh process (the environment's thresholds unset) maps a 1 MB block of its own...
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    code = "import test_parallel as t; print(t.mmapped_blocks_while_holding_1_mb())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=env | {"PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), *sys.path])})
    assert out.stdout.strip() == "1"
    # ...a worker of the stages' pool takes it from the heap (parallel.malloc_thresholds).
    with executor(1, None) as pool:
        assert list(pool.unordered(mmapped_blocks_while_holding_1_mb, [0])) == [0]
