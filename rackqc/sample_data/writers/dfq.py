"""Q-DAS ASCII transfer files (``.dfq``) as CMM rooms write them (``docs/formats.md``).

Header K-lines (K0100, K1001/1, K1002/1, then per characteristic K2001, K2002,
K2101, K2110, K2111, K2142), then one record per rack, either

- a **compact value line**: per characteristic ``value 0x14 attribute 0x14
  date/time 0x14 event 0x14 batch 0x14 cavity 0x14 operator 0x14 machine 0x14
  process-parameter 0x14 gage``, characteristics separated by ``0x0F``,
  followed by ``K0014/0`` (serial) and optionally ``K0006/0`` (batch) and
  ``K0008/0`` (operator); or
- **K-field lines**: ``K0001/i`` value, ``K0002/i`` attribute, ``K0004/i``
  date/time, ``K0014/i`` serial for each characteristic i.

Numbers carry 6 decimals with the file's decimal mark; dates are
``DD.MM.YYYY/HH:MM:SS``. Encodings cp1252, utf-8 or utf-8-sig (BOM); CRLF or LF.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Sequence

from rackqc.sample_data.writers._cmm import Characteristic, RackMeasurement
from rackqc.sample_data.writers._text import fixed, write_lines

FIELD_SEP = "\x14"
CHAR_SEP = "\x0f"
DATETIME_FORMAT = "%d.%m.%Y/%H:%M:%S"
DECIMALS = 6
#: Fields of a compact value line, in order.
LINE_FIELDS = ("value", "attribute", "date", "event", "batch", "cavity", "operator", "machine",
               "process_parameter", "gage")

Form = Literal["compact", "kfield"]


def header_lines(product_id: str, description: str, characteristics: Sequence[Characteristic],
                 decimal: str = ".") -> list[str]:
    """K0100, the part and the characteristic K-lines (limits only where given)."""
    lines = [f"K0100 {len(characteristics)}", f"K1001/1 {product_id}", f"K1002/1 {description}"]
    for i, c in enumerate(characteristics, start=1):
        lines += [f"K2001/{i} {i}", f"K2002/{i} {c.key}", f"K2101/{i} {fixed(c.nominal, DECIMALS, decimal)}"]
        if c.lower is not None:
            lines.append(f"K2110/{i} {fixed(c.lower, DECIMALS, decimal)}")
        if c.upper is not None:
            lines.append(f"K2111/{i} {fixed(c.upper, DECIMALS, decimal)}")
        lines.append(f"K2142/{i} {c.unit}")
    return lines


def compact_lines(rack: RackMeasurement, decimal: str = ".", n_fields: int = len(LINE_FIELDS),
                  batch_operator_lines: bool = False) -> list[str]:
    """The value line of one rack (its first ``n_fields`` fields) and the K-lines after it."""
    stamp = rack.measured_at.strftime(DATETIME_FORMAT)
    shared = {"date": stamp, "event": "", "batch": rack.batch or "", "cavity": "",
              "operator": rack.operator or "", "machine": rack.machine or "",
              "process_parameter": "", "gage": rack.gage or ""}
    names = LINE_FIELDS[:n_fields]
    cells = []
    for i, value in enumerate(rack.values):
        fields = shared | {"value": fixed(value, DECIMALS, decimal), "attribute": str(rack.attribute(i))}
        cells.append(FIELD_SEP.join(fields[name] for name in names))
    lines = [CHAR_SEP.join(cells), f"K0014/0 {rack.serial}"]
    if batch_operator_lines:
        lines += [f"K0006/0 {rack.batch or ''}", f"K0008/0 {rack.operator or ''}"]
    return lines


def kfield_lines(rack: RackMeasurement, decimal: str = ".") -> list[str]:
    """K0001/K0002/K0004/K0014 per characteristic of one rack."""
    stamp = rack.measured_at.strftime(DATETIME_FORMAT)
    lines = []
    for i, value in enumerate(rack.values, start=1):
        lines += [f"K0001/{i} {fixed(value, DECIMALS, decimal)}", f"K0002/{i} {rack.attribute(i - 1)}",
                  f"K0004/{i} {stamp}", f"K0014/{i} {rack.serial}"]
    return lines


def write_dfq(path: str | Path, product_id: str, description: str,
              characteristics: Sequence[Characteristic], racks: Sequence[RackMeasurement], *,
              form: Form | Sequence[Form] = "compact", encoding: str = "cp1252", newline: str = "\r\n",
              decimal: str = ".", n_fields: int = len(LINE_FIELDS),
              batch_operator_lines: bool = False) -> Path:
    """Write one DFQ file holding ``racks`` (one record each).

    Parameters
    ----------
    form : "compact", "kfield", or one of them per rack (a file may mix them)
    encoding : "cp1252", "utf-8" or "utf-8-sig" (UTF-8 with BOM)
    newline : "\\r\\n" or "\\n"
    decimal : "." or ","
    n_fields : fields written per characteristic of a compact line (1..10; the
        trailing ones are left out, as some CMM software does)
    batch_operator_lines : also write ``K0006/0`` and ``K0008/0`` after each compact line
    """
    forms = [form] * len(racks) if isinstance(form, str) else list(form)
    if len(forms) != len(racks):
        raise ValueError(f"{len(forms)} forms for {len(racks)} racks")
    lines = header_lines(product_id, description, characteristics, decimal)
    for rack, rack_form in zip(racks, forms):
        if len(rack.values) != len(characteristics):
            raise ValueError(f"rack {rack.serial}: {len(rack.values)} values "
                             f"for {len(characteristics)} characteristics")
        if rack_form == "compact":
            lines += compact_lines(rack, decimal, n_fields, batch_operator_lines)
        elif rack_form == "kfield":
            lines += kfield_lines(rack, decimal)
        else:
            raise ValueError(f"unknown DFQ form {rack_form!r}")
    return write_lines(path, lines, encoding, newline)
