"""rackqc.pipeline.parallel.windowed_map: in order, and never more than two windows handed out."""

from concurrent.futures import ThreadPoolExecutor

from rackqc.pipeline.ingest.run import _InProcess
from rackqc.pipeline.parallel import windowed_map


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
