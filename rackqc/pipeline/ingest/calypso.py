"""ZEISS CALYPSO table-file reader (``*_chr.txt``, with optional ``*_hdr.txt``).

The characteristics file is tab-separated with one header row, Windows-1252,
CRLF and a trailing tab on every line. Columns are found by header name, never
by position: stations differ (some write a ``unit`` column, most write dozens
of columns the pipeline does not use).

``uppertol``/``lowertol`` are tolerances relative to ``nominal`` (nominal 26,
uppertol 0.05, lowertol -0.05): the table stores the absolute limits
``nominal + uppertol`` and ``nominal + lowertol``.

The measurement time comes from the ``*_hdr.txt`` beside the file (columns
``date`` ``YYYY-MM-DD`` and ``time``); without it, from the file's modification
time (naive local time of the machine that reads it).
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

from rackqc.domain.errors import ReadError
from rackqc.domain.records import KIND_UNITS, CmmReport
from rackqc.pipeline.ingest.keymap import (
    DEFAULT_KEYMAP,
    KEYMAP_EXPECTED,
    KeyMap,
    UnitMismatch,
    cmm_frame,
    empty_cmm_columns,
    kind_factor,
    no_rack_characteristics,
)
from rackqc.pipeline.ingest.text import parse_decimal, read_text, split_lines

REQUIRED_COLUMNS = ("planid", "partnb", "id", "actual", "nominal", "uppertol", "lowertol")
OPTIONAL_COLUMNS = ("unit",)

CHR_SUFFIX = "_chr.txt"
HDR_SUFFIX = "_hdr.txt"

# hdr columns that obviously fit a table column, in order of preference.
# ``dmesn`` is the serial number of the measuring machine (DME).
_HDR_COLUMNS = {
    "operator": ("operid",),
    "machine": ("dmeid", "dmesn"),
    "batch": ("batch",),
}


def read_calypso(path: str | Path, keymap: KeyMap | None = None) -> CmmReport:
    """Read a CALYPSO ``*_chr.txt`` file of one or many racks into the long CMM table.

    Values, nominals and absolute limits are in the canonical unit of their
    kind (mm, deg, um), converted from the ``unit`` column when there is one;
    an empty tolerance gives a NaN limit. Rows whose ``id`` does not map to a
    contract key are left out; a file in which none maps raises
    :class:`ReadError`. ``attribute`` is 0: CALYPSO has no invalid-value flag.
    """
    path = Path(path)
    keymap = keymap or DEFAULT_KEYMAP
    text, _ = read_text(path)
    lines = split_lines(text)
    if not lines:
        raise ReadError(path, "line 1", "file is empty", "a header row of column names")
    cols = _columns(lines[0], path, REQUIRED_COLUMNS)
    width = max(cols[c] for c in REQUIRED_COLUMNS + OPTIONAL_COLUMNS if c in cols) + 1
    measured_at, meta = _measurement_meta(path)

    columns = empty_cmm_columns()
    seen: dict[tuple[str, str], int] = {}
    unmapped: list[str] = []
    for lineno, line in enumerate(lines[1:], 2):
        if not line.strip():
            continue
        fields = line.split("\t")
        if len(fields) < width:
            raise ReadError(path, f"line {lineno}", f"row has {len(fields)} fields",
                            f"at least {width}, to reach every column used")
        row = _Row(path, lineno, fields, cols)
        name = row.text("id")
        try:
            resolved = keymap.resolve(name)
        except ValueError as exc:
            raise ReadError(path, f"line {lineno}, column 'id'", str(exc), KEYMAP_EXPECTED) from None
        if resolved is None:
            unmapped.append(name)
            continue
        key, kind, space = resolved
        product, serial = row.required("planid"), row.required("partnb")
        if (serial, key) in seen:
            raise ReadError(path, f"line {lineno}", f"{key} of rack {serial} again",
                            f"each characteristic once per rack (first on line {seen[serial, key]})")
        seen[serial, key] = lineno
        factor = row.factor(kind)
        nominal = row.number("nominal")
        columns["product"].append(product)
        columns["rack_serial"].append(serial)
        columns["measured_at"].append(measured_at)
        columns["key"].append(key)
        columns["kind"].append(kind)
        columns["space"].append(space)
        columns["value"].append(row.number("actual") * factor)
        columns["nominal"].append(nominal * factor)
        columns["lower_limit"].append((nominal + row.number("lowertol")) * factor)
        columns["upper_limit"].append((nominal + row.number("uppertol")) * factor)
        columns["unit"].append(KIND_UNITS[kind])
        columns["attribute"].append(0)
        columns["batch"].append(meta["batch"])
        columns["operator"].append(meta["operator"])
        columns["machine"].append(meta["machine"])
        columns["source_line"].append(lineno)
    if not columns["key"]:
        raise no_rack_characteristics(path, "column 'id'", unmapped)
    return CmmReport(values=cmm_frame(columns, path), source=str(path))


def _columns(header: str, path: Path, required: tuple[str, ...]) -> dict[str, int]:
    """Positions of the used columns, by (case-insensitive) header name."""
    names = [n.strip().lower() for n in header.split("\t")]
    positions: dict[str, int] = {}
    for pos, name in enumerate(names):
        if name:
            positions.setdefault(name, pos)
    missing = [c for c in required if c not in positions]
    if missing:
        listed = ", ".join(repr(c) for c in missing)
        raise ReadError(path, "line 1 (header row)", f"column {listed} missing",
                        "columns " + ", ".join(required))
    return positions


class _Row:
    """One data row, with field access that names line and column on error."""

    __slots__ = ("path", "lineno", "fields", "cols")

    def __init__(self, path: Path, lineno: int, fields: list[str], cols: dict[str, int]):
        self.path, self.lineno, self.fields, self.cols = path, lineno, fields, cols

    def _where(self, column: str) -> str:
        return f"line {self.lineno}, column {column!r}"

    def text(self, column: str) -> str:
        return self.fields[self.cols[column]].strip()

    def required(self, column: str) -> str:
        value = self.text(column)
        if not value:
            raise ReadError(self.path, self._where(column), "empty", "a value in every row")
        return value

    def number(self, column: str) -> float:
        """The column as a number, NaN if empty."""
        raw = self.text(column)
        try:
            return parse_decimal(raw)
        except ValueError:
            raise ReadError(self.path, self._where(column), f"{raw!r} is not a number",
                            "a number with decimal point or comma") from None

    def factor(self, kind: str) -> float:
        """Unit factor to the kind's canonical unit; no ``unit`` column means canonical."""
        unit = self.text("unit") if "unit" in self.cols else None
        try:
            return kind_factor(kind, unit)
        except UnitMismatch as exc:
            raise ReadError(self.path, self._where("unit"), exc.problem, exc.expected) from None


def hdr_path(chr_path: str | Path) -> Path | None:
    """The ``*_hdr.txt`` belonging to a ``*_chr.txt``, or ``None`` if the name does not fit."""
    chr_path = Path(chr_path)
    if not chr_path.name.lower().endswith(CHR_SUFFIX):
        return None
    return chr_path.with_name(chr_path.name[: -len(CHR_SUFFIX)] + HDR_SUFFIX)


def _measurement_meta(chr_path: Path) -> tuple[datetime, dict[str, str | None]]:
    """Measurement time and batch/operator/machine: from the hdr file, else the chr's mtime."""
    hdr = hdr_path(chr_path)
    if hdr is None or not hdr.is_file():
        mtime = datetime.fromtimestamp(chr_path.stat().st_mtime).replace(microsecond=0)
        return mtime, dict.fromkeys(_HDR_COLUMNS)
    return _read_hdr(hdr)


def _read_hdr(path: Path) -> tuple[datetime, dict[str, str | None]]:
    text, _ = read_text(path)
    lines = [line for line in split_lines(text) if line.strip()]
    if len(lines) != 2:
        raise ReadError(path, "file", f"{len(lines)} non-empty lines",
                        "a header row and one row of values")
    cols = _columns(lines[0], path, ("date",))
    values = lines[1].split("\t")

    def get(column: str) -> str | None:
        pos = cols.get(column)
        value = values[pos].strip() if pos is not None and pos < len(values) else ""
        return value or None

    measured_at = _hdr_datetime(path, get("date"), get("time"))
    meta = {
        field: next((v for c in candidates if (v := get(c)) is not None), None)
        for field, candidates in _HDR_COLUMNS.items()
    }
    return measured_at, meta


def _hdr_datetime(path: Path, date: str | None, time: str | None) -> datetime:
    """``date`` ``YYYY-MM-DD`` and ``time`` ``HH:MM[:SS]``; a missing time is midnight."""
    text = f"{date or ''} {time or '00:00:00'}"
    for fmt in ("%Y-%m-%d %H:%M:%S", "%Y-%m-%d %H:%M"):
        try:
            return datetime.strptime(text, fmt)
        except ValueError:
            continue
    raise ReadError(path, "line 2, columns 'date', 'time'", f"date/time {text.strip()!r}",
                    "date YYYY-MM-DD and time HH:MM:SS")
