"""The documented queries of docs/queries.md and how a test compares a database's answer with pandas'."""

from __future__ import annotations

import math
import re
from decimal import Decimal
from pathlib import Path

import numpy as np
import pandas as pd

DOC = Path(__file__).parents[1] / "docs" / "queries.md"


def documented_queries() -> dict[int, str]:
    """Query number -> its SQL, from the '### N. title' sections of the document."""
    sections = re.findall(r"^### (\d+)\. .*?^```sql\n(.*?)^```", DOC.read_text(encoding="utf-8"),
                          flags=re.MULTILINE | re.DOTALL)
    return {int(n): sql for n, sql in sections}


def assert_same_rows(got: pd.DataFrame, want: pd.DataFrame) -> None:
    """The two frames hold the same rows in any order (numbers to 1e-9 relative), and want is not empty."""
    assert len(want) > 0, "the plant must give the query something to count"
    assert len(got.columns) == len(want.columns)
    got_rows, want_rows = _rows(got), _rows(want)
    assert len(got_rows) == len(want_rows)
    for g, w in zip(got_rows, want_rows):
        assert _same(g, w), (g, w)


def _cell(value):
    """A database's value in one comparable form: float for numbers, str for the rest, None for NULL."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA:
        return None
    if isinstance(value, (bool, np.bool_)):
        return float(value)
    if isinstance(value, (int, float, Decimal, np.integer, np.floating)):
        return float(value)
    return str(value)


def _rows(frame: pd.DataFrame) -> list[tuple]:
    rows = [tuple(_cell(v) for v in row) for row in frame.astype(object).itertuples(index=False)]
    return sorted(rows, key=lambda r: tuple("" if v is None else str(v) for v in r))


def _same(got: tuple, want: tuple) -> bool:
    for g, w in zip(got, want):
        if isinstance(w, float) and isinstance(g, float):
            if not math.isclose(g, w, rel_tol=1e-9, abs_tol=1e-12):
                return False
        elif g != w:
            return False
    return True
