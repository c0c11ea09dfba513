"""The one plausibility bound every reader applies to the numbers it accepts.

No steering gear, bench or CMM measures anything near a billion of its canonical
unit (mm, deg, µm, N, N·m, s): 1000 km of rack travel, 2.7 million pinion turns.
A finite number beyond it is a corrupt file (a flipped exponent bit, a station
writing its error code as a value), not a measurement, and would overflow the
sums and peak-to-peak statistics downstream. Tolerance violations are NOT this:
a rack out of its limits is a real measurement and is stored.
"""

from __future__ import annotations

import numpy as np

MAX_MAGNITUDE = 1e9


def first_implausible(values, allow_nan: bool = False) -> int | None:
    """Index of the first value that is infinite or beyond ±MAX_MAGNITUDE (or NaN, unless allowed), else None."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return None
    lo, hi = values.min(), values.max()     # NaN propagates and fails both comparisons
    if -MAX_MAGNITUDE <= lo and hi <= MAX_MAGNITUDE:
        return None
    fine = np.abs(values) <= MAX_MAGNITUDE
    if allow_nan:
        fine |= np.isnan(values)
    return None if fine.all() else int(np.argmin(fine))


def implausible(value: float, unit: str, what: str = "value") -> tuple[str, str]:
    """``(problem, expected)`` of a ReadError for a value :func:`first_implausible` found."""
    if not np.isfinite(value):
        return f"{what} {value} is not a finite number", "a finite number"
    return (f"{what} {value:g} {unit} is beyond ±{MAX_MAGNITUDE:g} {unit}",
            f"a plausible measurement, |value| ≤ {MAX_MAGNITUDE:g} {unit}")
