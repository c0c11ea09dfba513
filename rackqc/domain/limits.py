"""The one plausibility bound every reader applies to the numbers it accepts.

No steering gear, bench or CMM measures anything near a billion of its canonical
unit (mm, deg, µm, N, N·m, s): 1000 km of rack travel, 2.7 million pinion turns.
A finite number beyond it is a corrupt file (a flipped exponent bit, a station
writing its error code as a value), not a measurement, and would overflow the
sums and peak-to-peak statistics downstream. Tolerance violations are NOT this:
a rack out of its limits is a real measurement and is stored.
"""

from __future__ import annotations

from datetime import datetime, timedelta

import numpy as np

MAX_MAGNITUDE = 1e9

#: No plant file of rackqc's was measured before this; an earlier date is a reset clock.
EARLIEST_MEASUREMENT = datetime(2000, 1, 1)
#: How far ahead of this computer's clock a station's clock may run (time zones, drift).
CLOCK_AHEAD = timedelta(days=2)
#: A bench's sample rate may differ this much (relative) from what its header says.
RATE_TOLERANCE = 0.02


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


def implausible_time(when: datetime, now: datetime | None = None) -> tuple[str, str] | None:
    """``(problem, expected)`` of a ReadError if ``when`` (naive, plant time) is outside the sane window.

    A station clock of 9999-12-31 or 1970-01-01 is a reset or unset clock, not a
    measurement: stored, it became the dashboard's default night and overflowed its
    date arithmetic (issue 16, item 6).
    """
    latest = (now or datetime.now()) + CLOCK_AHEAD
    if EARLIEST_MEASUREMENT <= when <= latest:
        return None
    return (f"time {when.isoformat(sep=' ')} is outside the sane window",
            f"a time from {EARLIEST_MEASUREMENT:%Y-%m-%d} to {latest:%Y-%m-%d} (this computer's clock "
            f"+ {CLOCK_AHEAD.days} days): check the station's clock")
