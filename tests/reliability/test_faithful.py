"""Damage no reader can see is stored as written, not "detected".

A digit changed in a measured value gives another plausible number: the file
still keeps the contract (docs/reliability.md, "What is detectable"). These
tests change one measured value of a real file to another plausible number
and check that the reader returns exactly that number at exactly that place,
and every other value unchanged: the reader neither rejects it nor alters it.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from nptdms import ChannelObject, GroupObject, RootObject, TdmsFile, TdmsWriter

from rackqc.domain.channels import CHANNELS
from rackqc.domain.channels import TDMS_GROUP as GROUP

from corruptfiles import FORMATS

#: Bench channels whose values carry no structure the reader checks (time order, strokes, turns).
FREE_CHANNELS = ("rack_roll", "yoke_position", "rack_force", "pinion_torque")
_TOKEN = re.compile(rb"-?\d+[.,]\d+")


def _value_spans(kind: str, raw: bytes) -> list[tuple[int, int]]:
    """Byte spans of the measured values a plant's digit error could hit."""
    spans, pos, columns = [], 0, None
    for line in raw.split(b"\n"):
        start, pos = pos, pos + len(line) + 1
        if kind == "dfq" and line.startswith(b"K0001/"):                  # K-field form
            m = _TOKEN.search(line, 6)
            spans.append((start + m.start(), start + m.end()))
        elif kind == "dfq" and line and not line.startswith(b"K"):        # compact line: first field of each block
            offset = 0
            for block in line.split(b"\x0f"):
                value = block.split(b"\x14")[0]
                if _TOKEN.fullmatch(value):
                    spans.append((start + offset, start + offset + len(value)))
                offset += len(block) + 1
        elif kind in ("calypso", "bench_csv") and not line.startswith(b"#"):
            sep = b"\t" if kind == "calypso" else b","
            cells = line.rstrip(b"\r").split(sep)
            if columns is None:
                names = [c.split(b" [")[0].strip().lower() for c in cells]
                wanted = [b"actual"] if kind == "calypso" else [c.encode() for c in FREE_CHANNELS]
                columns = [names.index(w) for w in wanted if w in names]
                continue
            offset = 0
            for k, cell in enumerate(cells):
                if k in columns and _TOKEN.fullmatch(cell):
                    spans.append((start + offset, start + offset + len(cell)))
                offset += len(cell) + 1
    return spans


def _changed_number(old: bytes, factor: float) -> bytes:
    comma = b"," in old
    number = float(old.replace(b",", b"."))
    text = f"{number * factor:.6g}".encode()
    return text.replace(b".", b",") if comma else text


def _read(kind: str, raw: bytes, example: Path):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / example.name
        path.write_bytes(raw)
        if example.name.endswith("_chr.txt"):
            hdr = example.with_name(example.name.replace("_chr.txt", "_hdr.txt"))
            (Path(tmp) / hdr.name).write_bytes(hdr.read_bytes())
        record = FORMATS[kind].reader(path)
    return record.values[["value"]].to_numpy() if kind in ("dfq", "calypso") else record.data[
        [c for c in FREE_CHANNELS if c in record.data]].to_numpy()


@pytest.mark.parametrize("kind", ["dfq", "calypso", "bench_csv"])
def test_a_changed_digit_is_stored_as_written(kind):
    @settings(max_examples=25, deadline=None, derandomize=True, database=None)
    @given(data=st.data())
    def check(data):
        example = data.draw(st.sampled_from(FORMATS[kind].examples))
        raw = example.read_bytes()
        spans = [s for s in _value_spans(kind, raw) if float(raw[s[0]:s[1]].replace(b",", b".")) != 0]
        a, b = data.draw(st.sampled_from(spans))
        factor = data.draw(st.floats(0.5, 1.5).filter(lambda f: abs(f - 1) > 1e-3))
        new = _changed_number(raw[a:b], factor)
        before = _read(kind, raw, example)
        after = _read(kind, raw[:a] + new + raw[b:], example)
        changed = np.argwhere(before != after)
        assert len(changed) == 1, f"{len(changed)} values changed"
        (row, col), = changed
        ratio = float(new.replace(b",", b".")) / float(raw[a:b].replace(b",", b"."))
        assert after[row, col] == pytest.approx(before[row, col] * ratio, rel=1e-12)

    check()


@settings(max_examples=15, deadline=None, derandomize=True, database=None)
@given(data=st.data())
def test_a_changed_tdms_sample_is_stored_as_written(data, tmp_path_factory):
    example, = FORMATS["bench_tdms"].examples
    source = TdmsFile.read(example)
    channels = [c for c in source[GROUP].channels() if c.name in ("Rack roll", "Yoke position", "Rack force")]
    target = data.draw(st.sampled_from(channels))
    index = data.draw(st.integers(0, len(target) - 1))
    column = {"Rack roll": "rack_roll", "Yoke position": "yoke_position", "Rack force": "rack_force"}[target.name]
    # Any value a bench can measure (beyond its range the file's unit is wrong: refused, docs/ingest.md).
    limit = CHANNELS[column].bench_range
    value = data.draw(st.floats(-limit, limit, allow_nan=False))
    path = tmp_path_factory.mktemp("tdms") / example.name
    with TdmsWriter(path) as writer:
        objects = [RootObject(source.properties), GroupObject(GROUP)]
        for channel in source[GROUP].channels():
            samples = channel[:].copy()
            if channel is target:
                samples[index] = value
            objects.append(ChannelObject(GROUP, channel.name, samples, properties=channel.properties))
        writer.write_segment(objects)
    before, after = FORMATS["bench_tdms"].reader(example).data, FORMATS["bench_tdms"].reader(path).data
    assert after[column].iloc[index] == value            # the file's units are the canonical ones
    after.loc[index, column] = before.loc[index, column]
    assert after.equals(before)
