"""Every reader fed corrupted variants of the plant's real files: a clear ReadError or a record that keeps the contract."""

from __future__ import annotations

import tempfile
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from rackqc.domain.errors import ReadError
from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms

from corruptfiles import FORMATS, outcome, variants, write_variant

#: Variants per reader: the text formats have seven kinds of damage, TDMS three.
EXAMPLES = {"dfq": 150, "calypso": 100, "bench_csv": 150, "bench_tdms": 100, "product": 100}


@pytest.mark.parametrize("kind", list(FORMATS))
def test_reader_never_fails_unclearly(kind):
    tally = Counter()     # (damage, outcome) -> variants, printed for docs/reliability.md (pytest -s)

    @settings(max_examples=EXAMPLES[kind], deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(variant=variants(kind))
    def check(variant):
        with tempfile.TemporaryDirectory() as tmp:
            record, _ = outcome(kind, write_variant(Path(tmp), variant))
        tally[variant.damage, "accepted" if record is not None else "rejected"] += 1

    check()
    print(f"{kind}: {sum(tally.values())} variants, {dict(sorted(tally.items()))}")


def test_tdms_string_that_is_not_utf8_is_rejected_not_replaced(tmp_path):
    # Found by the fuzzing: npTDMS decodes a flipped byte in a serial to U+FFFD and only logs it,
    # so "PN\ufffd6-00001" passed as another pinion serial.
    example, = FORMATS["bench_tdms"].examples
    raw = bytearray(example.read_bytes())
    raw[raw.index(b"PN26-00001") + 2] ^= 0xCB
    path = tmp_path / example.name
    path.write_bytes(bytes(raw))
    with pytest.raises(ReadError, match=r"root property 'pinion_serial': bytes that are not UTF-8 text"):
        read_bench_tdms(path)
