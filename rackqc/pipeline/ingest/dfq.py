"""Q-DAS DFQ reader (AQDEF ASCII transfer format, ``.dfq``).

Two layers:

- :func:`parse_dfq` reads any Q-DAS file into a :class:`DfqDocument`: the
  header K-fields by characteristic index (``/0`` meaning all), and the value
  records (parts), loss-free: every value with its attribute, date/time, event,
  batch, cavity, operator, machine, process parameter, gage, serial, and any
  other K-field attached to it. It knows nothing of racks.
- :func:`read_dfq` maps the characteristic descriptions (``K2002``) to contract
  keys with a :class:`~rackqc.pipeline.ingest.keymap.KeyMap` and returns the long CMM
  table of ``records.CMM_COLUMNS`` in canonical units.

Why hand-written: no Python Q-DAS library reads what the contract needs. The
public Python reader, ``aqdefreader`` 1.3.0 (PyPI, released 2025-04; GitHub
successfactory/aqdef-reader), was checked against this project's files: it
parses the compact line's cavity/operator/machine/gage fields with ``int()``
and so fails on ``CMM1_20261130_a.dfq`` (empty cavity, machine ``CMM1``); of
the K-fields after a value line it keeps none (only K0001/K0002/K0004 in the
K-field form), so the rack serial ``K0014`` is lost; it drops values with
attribute 255/256; it reads dates with ``dateutil``, month first
(``05.06.2026`` becomes 6 May); it reads no decimal comma in value lines, and
reports problems with ``print``, without line numbers.

Speed: one pass over the lines with ``str.split``/``str.partition`` (no regex
per value), dates parsed once per distinct string, columns built as lists and
one DataFrame at the end.

Value-record rules (the contract leaves them open; settled here):

- In the K-field form a new record (part) starts at a ``K0001/i`` whose index
  the current record already has; that covers "``K0001/1`` comes again" and
  never merges two racks when a record lacks characteristic 1.
- A K-field ``K00xx/i`` after a value line sets that field of value ``i``,
  overriding the line's field; ``K00xx/0`` sets it for every value of the
  record whose own field is empty. So the most specific statement wins,
  whatever the order of the lines.
- An empty attribute means 0 (valid); an empty value is NaN.
"""

from __future__ import annotations

import gc
import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from functools import lru_cache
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
from rackqc.pipeline.ingest.text import parse_decimal, parse_optional_decimal, read_text, split_lines

#: Field separator inside one characteristic of a compact value line.
FIELD_SEP = "\x14"
#: Separator between characteristics of a compact value line.
CHAR_SEP = "\x0f"

#: The K-field each position of a compact value line stands for, and the
#: :class:`DfqValue` attribute it fills. K0014 (serial) never stands in the line.
VALUE_FIELDS = {
    "K0001": "value",
    "K0002": "attribute",
    "K0004": "measured_at",
    "K0005": "event",
    "K0006": "batch",
    "K0007": "cavity",
    "K0008": "operator",
    "K0010": "machine",
    "K0011": "process_parameter",
    "K0012": "gage",
}
_RECORD_FIELDS = VALUE_FIELDS | {"K0014": "serial"}
_N_LINE_FIELDS = len(VALUE_FIELDS)
_PADDING = [""] * _N_LINE_FIELDS

DATETIME_FORMAT = "%d.%m.%Y/%H:%M:%S"


@dataclass(slots=True)
class DfqValue:
    """One value of one characteristic in one record, as the file states it.

    ``value`` is in the characteristic's own unit (``K2142``), NaN if empty.
    Text fields are ``None`` when empty. ``extra`` holds the other K-fields
    attached to this value (``K0053/i``, ``K0080/i``, ...), raw.
    """

    index: int
    line: int
    value: float = math.nan
    attribute: int | None = None
    measured_at: datetime | None = None
    event: str | None = None
    batch: str | None = None
    cavity: str | None = None
    operator: str | None = None
    machine: str | None = None
    process_parameter: str | None = None
    gage: str | None = None
    serial: str | None = None
    extra: dict[str, str] = field(default_factory=dict)


@dataclass(slots=True)
class DfqPart:
    """One value record: a compact value line, or one round of ``K0001/i`` lines.

    ``values`` is keyed by characteristic index, in file order. ``fields``
    holds the ``/0`` K-fields attached to the record (``K0014/0``, ...), raw,
    and ``field_lines`` their line numbers.
    """

    line: int
    form: str  # "compact" or "k-field"
    values: dict[int, DfqValue]
    fields: dict[str, str] = field(default_factory=dict)
    field_lines: dict[str, int] = field(default_factory=dict)


@dataclass
class DfqDocument:
    """A whole Q-DAS file.

    ``header[i][code]`` is the raw header K-field ``code/i``; index 0 holds the
    ``/0`` fields and those written without index (``K0100``).
    """

    path: str
    encoding: str
    n_characteristics: int
    header: dict[int, dict[str, str]]
    header_lines: dict[tuple[int, str], int]
    parts: list[DfqPart]

    def get(self, code: str, index: int = 0, default: str | None = None) -> str | None:
        """Header field ``code/index``, else ``code/0``, else ``default``."""
        own = self.header.get(index, {}).get(code)
        if own is not None:
            return own
        return self.header.get(0, {}).get(code, default)

    def line_of(self, code: str, index: int = 0) -> int | None:
        """Line (1-based) of the header field :meth:`get` would return."""
        return self.header_lines.get((index, code), self.header_lines.get((0, code)))


class _FieldError(ValueError):
    """A field's text does not fit; the caller adds where it stands."""

    def __init__(self, code: str, raw: str, expected: str):
        super().__init__(raw)
        self.code = code
        self.raw = raw
        self.expected = expected


def _to_value(raw: str) -> float:
    try:
        return parse_decimal(raw)
    except ValueError:
        raise _FieldError("K0001", raw, "a number with decimal point or comma") from None


def _to_attribute(raw: str) -> int | None:
    if not raw:
        return None
    try:
        attribute = int(raw)
    except ValueError:
        attribute = -1
    if attribute < 0:
        raise _FieldError("K0002", raw, "an attribute code: 0, 129, 255 or 256")
    return attribute


def _to_datetime(raw: str) -> datetime | None:
    if not raw:
        return None
    try:
        return _parse_datetime(raw)
    except ValueError:
        raise _FieldError("K0004", raw, "date/time DD.MM.YYYY/HH:MM:SS") from None


@lru_cache(maxsize=4096)
def _parse_datetime(raw: str) -> datetime:
    # All values of a record share one time stamp: cache, strptime is slow.
    return datetime.strptime(raw.strip(), DATETIME_FORMAT)


def _to_text(raw: str) -> str | None:
    return raw or None


_CONVERTERS = {code: _to_text for code in _RECORD_FIELDS}
_CONVERTERS.update(K0001=_to_value, K0002=_to_attribute, K0004=_to_datetime)


def _field_error(path: str, where: str, exc: _FieldError) -> ReadError:
    name = _RECORD_FIELDS[exc.code]
    return ReadError(path, where, f"{name} ({exc.code}) is {exc.raw!r}", exc.expected)


class _Parser:
    """State of one pass over a DFQ file's lines."""

    def __init__(self, path: str):
        self.path = path
        self.n_characteristics: int | None = None
        self.header: dict[int, dict[str, str]] = {}
        self.header_lines: dict[tuple[int, str], int] = {}
        self.parts: list[DfqPart] = []
        self.part: DfqPart | None = None

    def feed(self, lines: list[str]) -> None:
        for lineno, line in enumerate(lines, 1):
            if not line.strip():
                continue
            if line[0] == "K":
                self._k_line(line, lineno)
            else:
                self._value_line(line, lineno)

    def finish(self) -> None:
        if self.n_characteristics is None:
            raise ReadError(self.path, "header", "K0100 (number of characteristics) missing",
                            "a line 'K0100 <n>' before the values")
        for part in self.parts:
            self._apply_record_fields(part)

    # -- lines -----------------------------------------------------------

    def _k_line(self, line: str, lineno: int) -> None:
        code, index, raw = self._split_k_line(line, lineno)
        if code.startswith("K00"):
            # K0001-K0099 describe values; everything else is header.
            self._record_field(code, index, raw, lineno)
            return
        self.header.setdefault(index, {})[code] = raw
        self.header_lines[(index, code)] = lineno
        if code == "K0100":
            self.n_characteristics = self._count(raw, lineno)

    def _split_k_line(self, line: str, lineno: int) -> tuple[str, int, str]:
        head, _, raw = line.partition(" ")
        code, slash, index = head.partition("/")
        if len(code) != 5 or not (code[1:].isascii() and code[1:].isdigit()):
            raise ReadError(self.path, f"line {lineno}", f"K-field code {head!r}",
                            "K followed by 4 digits, e.g. K2002/1")
        if not slash:
            return code, 0, raw.strip()
        if not (index.isascii() and index.isdigit()):
            raise ReadError(self.path, f"line {lineno}", f"K-field index in {head!r}",
                            "a characteristic number after '/', e.g. K2002/1")
        return code, int(index), raw.strip()

    def _count(self, raw: str, lineno: int) -> int:
        if not (raw.isascii() and raw.isdigit()) or int(raw) < 1:
            raise ReadError(self.path, f"line {lineno}", f"K0100 is {raw!r}",
                            "the number of characteristics, a positive integer")
        return int(raw)

    def _require_count(self, lineno: int) -> int:
        if self.n_characteristics is None:
            raise ReadError(self.path, f"line {lineno}",
                            "value record before K0100 (number of characteristics)",
                            "K0100 in the header")
        return self.n_characteristics

    def _value_line(self, line: str, lineno: int) -> None:
        n = self._require_count(lineno)
        blocks = line.split(CHAR_SEP)
        if len(blocks) == n + 1 and not blocks[-1]:
            blocks.pop()  # a separator after the last characteristic
        if len(blocks) != n:
            raise ReadError(self.path, f"line {lineno}",
                            f"value line has {len(blocks)} characteristics, K0100 says {n}",
                            f"{n} characteristics separated by byte 0x0F")
        values = {}
        for index, block in enumerate(blocks, 1):
            f = block.split(FIELD_SEP)
            if len(f) < _N_LINE_FIELDS:
                f += _PADDING[len(f):]
            elif len(f) > _N_LINE_FIELDS:
                raise ReadError(self.path, f"line {lineno}, characteristic {index}",
                                f"{len(f)} fields", f"at most {_N_LINE_FIELDS} separated by byte 0x14")
            try:
                values[index] = DfqValue(
                    index, lineno, _to_value(f[0]), _to_attribute(f[1]), _to_datetime(f[2]),
                    f[3] or None, f[4] or None, f[5] or None, f[6] or None,
                    f[7] or None, f[8] or None, f[9] or None,
                )
            except _FieldError as exc:
                raise _field_error(self.path, f"line {lineno}, characteristic {index}", exc) from None
        self.part = DfqPart(lineno, "compact", values)
        self.parts.append(self.part)

    def _record_field(self, code: str, index: int, raw: str, lineno: int) -> None:
        where = f"line {lineno}, {code}/{index}"
        if code == "K0001":
            self._k_field_value(index, raw, lineno, where)
            return
        part = self.part
        if part is None:
            raise ReadError(self.path, where, "value field before any value record",
                            "a compact value line or K0001 first")
        if index == 0:
            part.fields[code] = raw
            part.field_lines[code] = lineno
            return
        value = part.values.get(index)
        if value is None:
            raise ReadError(self.path, where, f"the record has no value of characteristic {index}",
                            f"K0001/{index} before {code}/{index}")
        attr = _RECORD_FIELDS.get(code)
        if attr is None:
            value.extra[code] = raw
            return
        try:
            setattr(value, attr, _CONVERTERS[code](raw))
        except _FieldError as exc:
            raise _field_error(self.path, where, exc) from None

    def _k_field_value(self, index: int, raw: str, lineno: int, where: str) -> None:
        n = self._require_count(lineno)
        if not 1 <= index <= n:
            raise ReadError(self.path, where, f"characteristic index {index}",
                            f"1..{n} (K0100)")
        part = self.part
        if part is None or part.form != "k-field" or index in part.values:
            part = self.part = DfqPart(lineno, "k-field", {})
            self.parts.append(part)
        try:
            part.values[index] = DfqValue(index, lineno, _to_value(raw))
        except _FieldError as exc:
            raise _field_error(self.path, where, exc) from None

    def _apply_record_fields(self, part: DfqPart) -> None:
        """Fill values' empty fields from the record's ``/0`` K-fields; default attribute 0."""
        for code, raw in part.fields.items():
            attr = _RECORD_FIELDS.get(code)
            if attr is None:
                continue
            try:
                converted = _CONVERTERS[code](raw)
            except _FieldError as exc:
                where = f"line {part.field_lines[code]}, {code}/0"
                raise _field_error(self.path, where, exc) from None
            for value in part.values.values():
                if getattr(value, attr) is None:
                    setattr(value, attr, converted)
        for value in part.values.values():
            if value.attribute is None:
                value.attribute = 0


@contextmanager
def _gc_paused():
    """Pause the cyclic garbage collector while a file is parsed and tabulated.

    A file of many racks makes hundreds of thousands of small value objects
    that form no reference cycles; the collector would scan them again and
    again while they are alive (measured on 2000 racks: parsing 3x, reading
    1.5x slower). Reference counting still frees everything; the previous
    GC state is restored, so nesting is harmless.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def parse_dfq(path: str | Path) -> DfqDocument:
    """Read any Q-DAS DFQ file, loss-free, without interpreting characteristics.

    Raises :class:`ReadError` for anything that breaks the format: undecodable
    bytes, a value line whose number of characteristics differs from ``K0100``,
    a non-numeric value, a bad date, ``K0100`` missing, ...
    """
    path = str(path)
    text, encoding = read_text(path)
    parser = _Parser(path)
    with _gc_paused():
        parser.feed(split_lines(text))
    parser.finish()
    return DfqDocument(
        path=path,
        encoding=encoding,
        n_characteristics=parser.n_characteristics,
        header=parser.header,
        header_lines=parser.header_lines,
        parts=parser.parts,
    )


@dataclass(frozen=True, slots=True)
class _RackCharacteristic:
    """A header characteristic that maps to a contract key, limits in canonical units."""

    index: int
    key: str
    kind: str
    space: int
    factor: float  # file unit -> canonical unit
    nominal: float
    lower: float
    upper: float


def read_dfq(path: str | Path, keymap: KeyMap | None = None) -> CmmReport:
    """Read a DFQ CMM report of one or many racks into the long CMM table.

    Values, nominals and limits (``K2110``/``K2111``, NaN if absent) are in
    the canonical unit of their kind (mm, deg, um), converted from ``K2142``.
    Characteristics whose ``K2002`` does not map to a contract key are left
    out; a file in which none maps raises :class:`ReadError`. Rows with
    attribute 129/255/256 are kept with their attribute.
    """
    with _gc_paused():
        doc = parse_dfq(path)
        chars, unmapped = _rack_characteristics(doc, keymap or DEFAULT_KEYMAP)
        product = doc.get("K1001", 1)
        if not product:
            raise ReadError(doc.path, "header", "K1001/1 (product id) missing",
                            "the drawing id, e.g. 'K1001/1 RP7-M20'")
        if not doc.parts:
            raise ReadError(doc.path, "end of file", "no value records",
                            "a compact value line or K0001/i lines per rack")
        columns = empty_cmm_columns()
        for part in doc.parts:
            _add_part(columns, part, chars, product, doc.path)
        values = cmm_frame(columns, doc.path)
    warnings = tuple(f"{doc.path}: {where}: characteristic {name!r} maps to no contract key and was left out "
                     f"(expected a contract key such as HELIX_L_07, or a [characteristics] pattern in rackqc.toml)"
                     for where, name in unmapped)
    return CmmReport(values=values, source=doc.path, part_description=doc.get("K1002", 1), warnings=warnings)


def _rack_characteristics(doc: DfqDocument, keymap: KeyMap
                          ) -> tuple[list[_RackCharacteristic], list[tuple[str, str]]]:
    """The characteristics that map to contract keys, and ``(where, name)`` of those that map to none."""
    chars = []
    unmapped = []
    unmapped_at: list[tuple[int, str]] = []
    seen: dict[str, int] = {}
    for index in range(1, doc.n_characteristics + 1):
        name = doc.get("K2002", index)
        if name is None:
            continue
        try:
            resolved = keymap.resolve(name)
        except ValueError as exc:
            raise ReadError(doc.path, _where(doc, "K2002", index), str(exc), KEYMAP_EXPECTED) from None
        if resolved is None:
            unmapped.append(name)
            unmapped_at.append((index, name))
            continue
        key, kind, space = resolved
        if key in seen:
            raise ReadError(doc.path, _where(doc, "K2002", index),
                            f"characteristic {index} ({name!r}) maps to {key}, as characteristic "
                            f"{seen[key]} does", "each contract key once per file header")
        seen[key] = index
        factor = _factor(doc, index, kind)
        chars.append(_RackCharacteristic(
            index, key, kind, space, factor,
            _limit(doc, "K2101", index) * factor,
            _limit(doc, "K2110", index) * factor,
            _limit(doc, "K2111", index) * factor,
        ))
    if not chars:
        raise no_rack_characteristics(doc.path, "header (K2002)", unmapped)
    return chars, [(_where(doc, "K2002", i), name) for i, name in unmapped_at]


def _where(doc: DfqDocument, code: str, index: int) -> str:
    line = doc.line_of(code, index)
    return f"line {line}, {code}/{index}" if line else f"{code}/{index}"


def _factor(doc: DfqDocument, index: int, kind: str) -> float:
    unit = doc.get("K2142", index)
    try:
        return kind_factor(kind, unit)
    except UnitMismatch as exc:
        raise ReadError(doc.path, _where(doc, "K2142", index), exc.problem, exc.expected) from None


def _limit(doc: DfqDocument, code: str, index: int) -> float:
    raw = doc.get(code, index)
    try:
        return parse_optional_decimal(raw)
    except ValueError:
        raise ReadError(doc.path, _where(doc, code, index), f"{raw!r} is not a number",
                        "a number with decimal point or comma") from None


def _add_part(columns: dict[str, list], part: DfqPart, chars: list[_RackCharacteristic],
              product: str, path: str) -> None:
    """Append one record's rack values to the column lists."""
    present = [(c, v) for c in chars if (v := part.values.get(c.index)) is not None]
    if not present:
        return
    # A value without its own date takes the record's: one rack, one measurement.
    stamp = next((v.measured_at for v in part.values.values() if v.measured_at), None)
    if stamp is None:
        raise ReadError(path, f"line {part.line}", "value record has no date/time (K0004)",
                        "DD.MM.YYYY/HH:MM:SS")
    for _, v in present:
        if v.serial is None:
            raise ReadError(path, f"line {v.line}", "value record has no rack serial (K0014)",
                            "K0014/0 after the value line, or K0014/i")
    n = len(present)
    columns["product"] += [product] * n
    columns["rack_serial"] += [v.serial for _, v in present]
    columns["measured_at"] += [v.measured_at or stamp for _, v in present]
    columns["key"] += [c.key for c, _ in present]
    columns["kind"] += [c.kind for c, _ in present]
    columns["space"] += [c.space for c, _ in present]
    columns["value"] += [v.value * c.factor for c, v in present]
    columns["nominal"] += [c.nominal for c, _ in present]
    columns["lower_limit"] += [c.lower for c, _ in present]
    columns["upper_limit"] += [c.upper for c, _ in present]
    columns["unit"] += [KIND_UNITS[c.kind] for c, _ in present]
    columns["attribute"] += [v.attribute for _, v in present]
    columns["batch"] += [v.batch for _, v in present]
    columns["operator"] += [v.operator for _, v in present]
    columns["machine"] += [v.machine for _, v in present]
    columns["source_line"] += [v.line for _, v in present]
