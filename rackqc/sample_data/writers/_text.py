"""Small helpers every text writer shares: numbers with a decimal mark, bytes, file times."""

from __future__ import annotations

import math
import os
import time
from datetime import datetime
from pathlib import Path
from typing import Iterable


def fixed(value: float | None, decimals: int, decimal: str = ".") -> str:
    """``value`` with ``decimals`` digits after the decimal mark; empty for None or NaN."""
    if value is None or math.isnan(value):
        return ""
    text = f"{value:.{decimals}f}"
    return text if decimal == "." else text.replace(".", decimal)


def write_lines(path: str | Path, lines: Iterable[str], encoding: str, newline: str) -> Path:
    """Write ``lines``, each ended by ``newline``, in ``encoding`` ("utf-8-sig" adds the BOM)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes("".join(line + newline for line in lines).encode(encoding))
    return path


def set_mtime(path: str | Path, when: datetime) -> None:
    """Give ``path`` the plant-local modification time ``when`` (readers may fall back on it)."""
    stamp = time.mktime(when.timetuple())
    os.utime(path, (stamp, stamp))
