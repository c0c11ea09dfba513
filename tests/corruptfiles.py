"""Corrupted variants of the plant's real files, and what a reader may make of them.

A variant is one damage done to a real file's bytes, the kinds a transfer, a
disk or a badly configured station cause: truncation, flipped bytes, another
encoding, a field or line dropped or repeated, a number replaced by NaN, inf or
a huge value. :func:`variants` draws them with hypothesis; :func:`outcome` feeds
one to a reader and checks the only two acceptable answers: a clear
:class:`ReadError`, or a record that keeps the contract (finite values within
:data:`~rackqc.domain.limits.MAX_MAGNITUDE`, time increasing, keys known).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

from rackqc.domain.errors import ReadError
from rackqc.domain.limits import MAX_MAGNITUDE
from rackqc.domain.product import Product, read_product
from rackqc.domain.records import BenchRun, CmmReport
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms
from rackqc.pipeline.ingest.calypso import read_calypso
from rackqc.pipeline.ingest.dfq import read_dfq
from rackqc.pipeline.ingest.keymap import CONTRACT_KEY

from plantfiles import DATA


@dataclass(frozen=True)
class Format:
    """How to damage one kind of file: its encoding, field separator and real examples."""

    reader: object
    examples: tuple[Path, ...]
    encoding: str | None       # the contract's encoding; None: binary (TDMS), no text damage
    separator: str | None      # between fields of a line


CMM, BENCH = DATA / "cmm", DATA / "bench"
FORMATS = {
    "dfq": Format(read_dfq, (CMM / "CMM1_20261130_a.dfq", CMM / "CMM1_20261130_b.dfq"), "utf-8", "\x0f"),
    "calypso": Format(read_calypso, (CMM / "RP7-M20_RK26-00004_chr.txt",), "cp1252", "\t"),
    "bench_csv": Format(read_bench_csv, (BENCH / "GS26-00004_rack_drive.csv", BENCH / "GS26-00002_pinion_drive.csv"),
                        "utf-8", ","),
    "bench_tdms": Format(read_bench_tdms, (BENCH / "GS26-00001_rack_drive.tdms",), None, None),
    "product": Format(read_product, (DATA / "products" / "RP7-M20.toml",), "utf-8", "\n"),
}

#: What a station, a spreadsheet or a failing disk writes in place of a number.
SPECIAL_NUMBERS = ("nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e400", "1e30",
                   "9" * 40, "1e-400", "0x10", "1_000", "--1", "1..2", "")
OTHER_ENCODINGS = ("utf-16", "utf-16-le", "utf-32", "cp1252", "latin-1", "cp437", "utf-8-sig")
_NUMBER = re.compile(rb"-?\d+[.,]\d+|(?<![\w.])\d+(?![\w.])")


def _text_of(raw: bytes, fmt: Format) -> tuple[str, str]:
    """The file's text and the encoding to write it back in (a BOM is kept)."""
    for encoding in ("utf-8-sig" if raw.startswith(b"\xef\xbb\xbf") else "utf-8", "cp1252"):
        try:
            return raw.decode(encoding), encoding
        except UnicodeDecodeError:
            continue
    raise AssertionError("an example file is not in its own encoding")


@st.composite
def truncated(draw, raw: bytes, fmt: Format):
    at = draw(st.integers(0, len(raw) - 1))
    return f"truncated at byte {at}", raw[:at]


@st.composite
def flipped(draw, raw: bytes, fmt: Format):
    flips = draw(st.lists(st.tuples(st.integers(0, len(raw) - 1), st.integers(1, 255)), min_size=1, max_size=3))
    out = bytearray(raw)
    for at, mask in flips:
        out[at] ^= mask
    return f"bytes flipped {flips}", bytes(out)


@st.composite
def reencoded(draw, raw: bytes, fmt: Format):
    text, own = _text_of(raw, fmt)
    encoding = draw(st.sampled_from([e for e in OTHER_ENCODINGS if e != own]))
    return f"re-encoded as {encoding}", text.encode(encoding, errors="replace")


def _lines(raw: bytes, fmt: Format) -> tuple[list[str], str]:
    text, encoding = _text_of(raw, fmt)
    return text.split("\n"), encoding


@st.composite
def field_dropped(draw, raw: bytes, fmt: Format):
    lines, encoding = _lines(raw, fmt)
    k = draw(st.integers(0, len(lines) - 1))
    cells = lines[k].split(fmt.separator)
    j = draw(st.integers(0, len(cells) - 1))
    lines[k] = fmt.separator.join(cells[:j] + cells[j + 1:])
    return f"line {k + 1}: field {j + 1} dropped", "\n".join(lines).encode(encoding)


@st.composite
def field_added(draw, raw: bytes, fmt: Format):
    lines, encoding = _lines(raw, fmt)
    k = draw(st.integers(0, len(lines) - 1))
    cells = lines[k].split(fmt.separator)
    j = draw(st.integers(0, len(cells)))
    extra = draw(st.sampled_from(["", "0", "1.5", "x", "K0001/1 3"]))
    lines[k] = fmt.separator.join(cells[:j] + [extra] + cells[j:])
    return f"line {k + 1}: field {extra!r} added at {j + 1}", "\n".join(lines).encode(encoding)


@st.composite
def line_dropped_or_repeated(draw, raw: bytes, fmt: Format):
    lines, encoding = _lines(raw, fmt)
    k = draw(st.integers(0, len(lines) - 1))
    repeat = draw(st.booleans())
    lines[k:k + 1] = [lines[k]] * 2 if repeat else []
    return f"line {k + 1} {'repeated' if repeat else 'dropped'}", "\n".join(lines).encode(encoding)


@st.composite
def number_replaced(draw, raw: bytes, fmt: Format):
    numbers = list(_NUMBER.finditer(raw))
    m = numbers[draw(st.integers(0, len(numbers) - 1))]
    special = draw(st.sampled_from(SPECIAL_NUMBERS))
    return (f"number {m.group().decode()!r} at byte {m.start()} replaced by {special!r}",
            raw[:m.start()] + special.encode() + raw[m.end():])


TEXT_DAMAGE = (truncated, flipped, reencoded, field_dropped, field_added, line_dropped_or_repeated, number_replaced)
BINARY_DAMAGE = (truncated, flipped, number_replaced)


class Variant:
    """One damaged example; not a dataclass, so that hypothesis prints the damage rather than the bytes."""

    def __init__(self, example: Path, damage: str, what: str, damaged: bytes):
        self.example, self.damage, self.what, self.damaged = example, damage, what, damaged

    def __repr__(self) -> str:
        return f"Variant({self.example.name}: {self.what})"


def variants(kind: str):
    """:class:`Variant` of the real examples of reader ``kind``."""
    fmt = FORMATS[kind]
    damage = TEXT_DAMAGE if fmt.encoding else BINARY_DAMAGE

    @st.composite
    def one(draw):
        example = draw(st.sampled_from(fmt.examples))
        raw = example.read_bytes()
        name, (what, damaged) = draw(st.one_of(*(d(raw, fmt).map(lambda r, n=d.__name__: (n, r)) for d in damage)))
        return Variant(example, name, what, damaged)

    return one()


def write_variant(folder: Path, variant: Variant) -> Path:
    """The damaged file under the example's own name (and its companion, if it has one)."""
    example = variant.example
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / example.name
    target.write_bytes(variant.damaged)
    if example.name.endswith("_chr.txt"):
        hdr = example.with_name(example.name.replace("_chr.txt", "_hdr.txt"))
        (folder / hdr.name).write_bytes(hdr.read_bytes())
    return target


def assert_clear(error: ReadError, path: Path) -> None:
    """A message a plant engineer can act on: the file, where in it, what is wrong, what was expected."""
    message = str(error)
    assert error.path == str(path) and message.startswith(str(path)), message
    assert error.where.strip() and error.problem.strip(), message
    assert error.expected and error.expected.strip(), f"no expectation stated: {message}"
    assert len(message) < 1500, f"message too long to read: {message[:300]}..."


def outcome(kind: str, path: Path):
    """``(record, None)`` or ``(None, error)`` after checking the error is clear; any other exception fails."""
    try:
        record = FORMATS[kind].reader(path)
    except ReadError as error:
        assert_clear(error, path)
        return None, error
    assert_keeps_contract(record)
    return record, None


def assert_keeps_contract(record) -> None:
    """What any accepted record guarantees, however damaged its file was."""
    if isinstance(record, CmmReport):
        v = record.values
        assert len(v) > 0
        numbers = v[["value", "nominal", "lower_limit", "upper_limit"]].to_numpy()
        # NaN is the contract's empty field; anything else must be a plain, bounded number.
        assert not np.isinf(numbers).any()
        assert (np.abs(numbers[~np.isnan(numbers)]) <= MAX_MAGNITUDE).all()
        assert v["key"].map(lambda k: CONTRACT_KEY.fullmatch(k) is not None).all()
        assert v["measured_at"].notna().all() and (v["rack_serial"].str.len() > 0).all()
    elif isinstance(record, BenchRun):
        data = record.data.to_numpy(dtype=float)
        assert np.isfinite(data).all() and (np.abs(data) <= MAX_MAGNITUDE).all()
        assert (np.diff(record.data["time"].to_numpy()) > 0).all()
        assert len(record.data) >= 2
    else:
        assert isinstance(record, Product)
        for section in record.model_dump().values():
            for value in section.values():
                for number in value if isinstance(value, (tuple, list)) else [value]:
                    if isinstance(number, float):
                        assert math.isfinite(number) and abs(number) <= MAX_MAGNITUDE
