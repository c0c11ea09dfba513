"""Text helpers shared by the readers: decoding, lines, numbers, unit spellings.

Plant files come in Windows-1252 or UTF-8 (with or without BOM), with CRLF or
LF line ends and a decimal point or comma. These helpers settle that once, so
every reader treats it alike. Failures are plain ``ValueError`` (numbers) or
:class:`ReadError` (decoding, which knows the file); readers add the line and
field to the former.
"""

from __future__ import annotations

import math
from pathlib import Path

from rackqc.domain.errors import ReadError

_BOMS_UNSUPPORTED = {
    b"\xff\xfe": "UTF-16 LE",
    b"\xfe\xff": "UTF-16 BE",
}


def decode(data: bytes, path: str | Path) -> tuple[str, str]:
    """Decode a plant file's bytes; return ``(text, encoding)``.

    A UTF-8 BOM means UTF-8. Without one, strict UTF-8 is tried first: a
    Windows-1252 file with any byte above 0x7F (``µ`` is 0xB5) is almost never
    valid UTF-8, so the guess is safe. Everything else is read as Windows-1252;
    bytes that code page leaves undefined (0x81, 0x8D, 0x8F, 0x90, 0x9D) make a
    :class:`ReadError` naming their line.
    """
    if data.startswith(b"\xef\xbb\xbf"):
        return _decode_or_fail(data, 3, "utf-8", path), "utf-8-sig"
    for bom, name in _BOMS_UNSUPPORTED.items():
        if data.startswith(bom):
            raise ReadError(path, "byte 0", f"{name} byte-order mark", "Windows-1252 or UTF-8")
    try:
        return data.decode("utf-8"), "utf-8"
    except UnicodeDecodeError:
        return _decode_or_fail(data, 0, "cp1252", path), "cp1252"


def _decode_or_fail(data: bytes, start: int, encoding: str, path: str | Path) -> str:
    try:
        return data[start:].decode(encoding)
    except UnicodeDecodeError as exc:
        offset = start + exc.start
        line = data.count(b"\n", 0, offset) + 1
        raise ReadError(
            path,
            f"line {line}",
            f"byte 0x{data[offset]:02X} cannot be decoded as {encoding}",
            "text in Windows-1252 or UTF-8",
        ) from None


def read_text(path: str | Path) -> tuple[str, str]:
    """Read and decode a whole file; return ``(text, encoding)``.

    ``OSError`` (missing file, permissions) is left to the caller: it is a
    problem of the inbox, not of the file's content.
    """
    return decode(Path(path).read_bytes(), path)


def split_lines(text: str) -> list[str]:
    """Split on LF or CRLF, without line ends; ``lines[n - 1]`` is line ``n``.

    Not ``str.splitlines``: it also splits on control characters such as
    0x1C-0x1E and U+0085, which would shift line numbers in error messages. A
    final line end does not produce an empty last line.
    """
    lines = text.replace("\r\n", "\n").split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def parse_decimal(text: str) -> float:
    """A number written with a decimal point or comma; a blank field is NaN.

    Raises ``ValueError`` for anything else, including what ``float`` would
    let through but no measuring machine writes: ``nan``, ``inf``, ``1_000``.
    """
    try:
        number = float(text)
    except ValueError:
        if not text.strip():
            return math.nan
        if "," not in text:
            raise
        # One comma only: "1.234,5" (thousands separators) stays an error.
        number = float(text.replace(",", ".", 1))
    if "_" in text or not math.isfinite(number):
        raise ValueError(f"not a plain decimal number: {text!r}")
    return number


def parse_optional_decimal(text: str | None) -> float:
    """Like :func:`parse_decimal`, but a missing field (``None``) is NaN too."""
    return math.nan if text is None else parse_decimal(text)


# The micro sign comes as U+00B5 (Latin-1 and Windows-1252 byte 0xB5) or as
# Greek mu U+03BC, depending on the writer; the contract's ASCII form is "u".
_UNIT_SPELLINGS = {
    "µm": "um",
    "μm": "um",
    "°": "deg",
}


def normalize_unit(unit: str) -> str:
    """One spelling per unit: ``"µm"``/``"μm"`` -> ``"um"``, ``"°"`` -> ``"deg"``."""
    unit = unit.strip()
    return _UNIT_SPELLINGS.get(unit, unit)
