"""Bench logs as CSV (``docs/formats.md``, "Bench logs / CSV").

Layout: UTF-8 (a BOM is tolerated), a header block of ``# key: value`` lines,
one row of column names ``name [unit]``, then comma-separated numbers. The
small header is parsed in Python; the data go straight to pyarrow's CSV
parser, which is the whole cost of reading a file.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from rackqc.domain.channels import CHANNEL_UNITS
from rackqc.domain.errors import ReadError
from rackqc.domain.records import BenchRun
from rackqc.pipeline.ingest.bench_common import REQUIRED_KEYS, finish_run, parse_meta, require_channels

#: Header keys of a CSV: the TDMS root properties plus the sample rate.
CSV_KEYS = REQUIRED_KEYS + ("sample_rate_hz",)

_BOM = b"\xef\xbb\xbf"
_COLUMN = re.compile(r"(?P<name>[^\[\]]*?)\s*\[(?P<unit>[^\[\]]*)\]")


def read_bench_csv(path: str | Path) -> BenchRun:
    """Read one bench CSV into a BenchRun in canonical units.

    Raises ReadError naming the line (and column) of the first thing that
    breaks the contract.
    """
    path = Path(path)
    raw = path.read_bytes()
    header, key_lines, columns, line_offset, data_start = _read_head(raw, path)
    meta, extra = parse_meta(header, path, where=lambda key: f"line {key_lines[key]}",
                             block=f"header block (before line {line_offset})",
                             required=CSV_KEYS)
    require_channels(meta.test, columns, path, where=f"line {line_offset}",
                     label=lambda c: f"column '{c}'")
    values = _read_data(raw, data_start, list(columns), path, line_offset)
    return finish_run(meta, extra, values, columns, path, line_offset=line_offset)


def _read_head(raw: bytes, path: Path):
    """Parse the header block and the column row.

    Returns the header (key -> value), the line of each key, the columns
    (canonical name -> unit, in file order), the line of the column row (which
    is the number of lines before the data) and the byte offset of the data.
    """
    header: dict[str, str] = {}
    key_lines: dict[str, int] = {}
    pos = len(_BOM) if raw.startswith(_BOM) else 0
    lineno = 0
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        end = len(raw) if end < 0 else end
        lineno += 1
        line = _decode(raw[pos:end], path, lineno).strip()
        pos = end + 1
        if not line:
            continue
        if not line.startswith("#"):
            return header, key_lines, _parse_columns(line, path, lineno), lineno, pos
        key, colon, value = line[1:].partition(":")
        key = key.strip()
        if not colon or not key:
            raise ReadError(path, f"line {lineno}", f"header line '{line}' has no key",
                            "'# key: value'")
        if key in header:
            raise ReadError(path, f"line {lineno}", f"key '{key}' again (first on line "
                            f"{key_lines[key]})", "each header key once")
        header[key], key_lines[key] = value.strip(), lineno
    raise ReadError(path, f"line {lineno}", "the file ends before the row of column names",
                    "a row 'name [unit], ...' after the header block")


def _parse_columns(line: str, path: Path, lineno: int) -> dict[str, str]:
    """Column row ``name [unit], ...`` -> {canonical name: unit}."""
    columns: dict[str, str] = {}
    for k, cell in enumerate(line.split(","), start=1):
        match = _COLUMN.fullmatch(cell.strip())
        if match is None:
            raise ReadError(path, f"line {lineno}, column {k}",
                            f"column name '{cell.strip()}' has no [unit]",
                            "'name [unit]', e.g. 'rack_roll [deg]'")
        name = match["name"]
        if name not in CHANNEL_UNITS:
            raise ReadError(path, f"line {lineno}, column {k}", f"unknown column '{name}'",
                            "one of " + ", ".join(CHANNEL_UNITS))
        if name in columns:
            raise ReadError(path, f"line {lineno}, column {k}", f"column '{name}' again",
                            "each column once")
        columns[name] = match["unit"].strip()
    return columns


def _read_data(raw: bytes, start: int, names: list[str], path: Path,
               line_offset: int) -> dict[str, np.ndarray]:
    """The data rows as float64 arrays, one per column."""
    end = len(raw)
    while end > start and raw[end - 1] in b" \t\r\n":   # trailing blank lines
        end -= 1
    if end == start:
        return {name: np.empty(0) for name in names}
    options = dict(
        # One thread: the ingest pool's processes are the parallelism, and pyarrow's threads only
        # contend with them for the cores (a ~200 kB bench log is one of its 1 MB blocks: nothing to split).
        read_options=pacsv.ReadOptions(column_names=names, use_threads=False),
        # Blank lines must stay rows, or line numbers in messages would drift.
        parse_options=pacsv.ParseOptions(ignore_empty_lines=False),
        # No null spellings: an empty or "NA" cell is an error, not a NaN.
        convert_options=pacsv.ConvertOptions(
            column_types={name: pa.float64() for name in names}, null_values=[],
            strings_can_be_null=False, quoted_strings_can_be_null=False),
    )
    try:
        table = pacsv.read_csv(pa.BufferReader(memoryview(raw)[start:end]), **options)
    except pa.ArrowInvalid as exc:
        raise _first_bad_cell(raw[start:end], names, path, line_offset, exc) from None
    return {name: table.column(i).to_numpy() for i, name in enumerate(names)}


def _first_bad_cell(data: bytes, names: list[str], path: Path, line_offset: int,
                    exc: Exception) -> ReadError:
    """Find the line pyarrow stumbled on; slow, so only run after it failed."""
    lines = data.decode("utf-8", errors="replace").split("\n")
    for k, line in enumerate(lines, start=line_offset + 1):
        cells = line.rstrip("\r").split(",")
        if len(cells) != len(names):
            return ReadError(path, f"line {k}", f"{len(cells)} field(s)",
                             f"{len(names)} comma-separated numbers, one per column")
        for name, cell in zip(names, cells):
            if not _is_number(cell):
                return ReadError(path, f"line {k}, column '{name}'",
                                 f"'{cell.strip()}' is not a number",
                                 "a number with decimal point")
    return ReadError(path, f"lines {line_offset + 1}-{line_offset + len(lines)}", str(exc),
                     "comma-separated numbers")


def _is_number(cell: str) -> bool:
    # float() also takes "1_000", which pyarrow (rightly) does not.
    text = cell.strip().strip('"')
    try:
        float(text)
    except ValueError:
        return False
    return "_" not in text


def _decode(line: bytes, path: Path, lineno: int) -> str:
    try:
        return line.decode("utf-8")
    except UnicodeDecodeError:
        raise ReadError(path, f"line {lineno}", "the text is not UTF-8", "UTF-8") from None
