"""What every reader returns: one shape per kind of plant file, in canonical units.

Canonical units (``docs/formats.md``): mm, deg, µm for yoke travel, pitch and form,
N, N·m, s. Readers convert; nothing downstream ever sees a file's own unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from functools import cached_property

import numpy as np
import pandas as pd

#: Columns of the long CMM table: one row per rack x tooth space x characteristic.
CMM_COLUMNS = [
    "product",        # str, drawing id, e.g. "RP7-M20"
    "rack_serial",    # str
    "measured_at",    # datetime64 (naive, plant local time)
    "key",            # contract key, e.g. "HELIX_L_07"
    "kind",           # key without the space number: POS, HELIX_L, HELIX_R, PRESS_L, PRESS_R, PITCH, OVERBALL, FORM_L, FORM_R
    "space",          # int, tooth-space number jj
    "value",          # float, canonical unit (NaN when the file had no value)
    "nominal",        # float or NaN
    "lower_limit",    # float or NaN, absolute (not relative to nominal)
    "upper_limit",    # float or NaN, absolute
    "unit",           # canonical unit string of the kind: "mm", "deg" or "um"
    "attribute",      # int: 0 valid, 129 invalid, 255 placeholder, 256 deleted
    "batch",          # str or None
    "operator",       # str or None
    "machine",        # str or None
    "source_line",    # int, 1-based line in the source file where the value stands
]

#: Canonical unit of each characteristic kind.
KIND_UNITS = {
    "POS": "mm",
    "HELIX_L": "deg",
    "HELIX_R": "deg",
    "PRESS_L": "deg",
    "PRESS_R": "deg",
    "PITCH": "um",
    "OVERBALL": "mm",
    "FORM_L": "um",
    "FORM_R": "um",
}

#: Attribute codes whose value must not be used as a measurement (K0002).
UNUSABLE_ATTRIBUTES = (129, 255, 256)

@dataclass(frozen=True)
class BenchMeta:
    """Header of one bench run (TDMS root properties or CSV ``# key: value`` lines)."""

    gear_set_serial: str
    rack_serial: str
    pinion_serial: str
    product: str
    test: str                     # a BenchTest (rackqc.domain.channels)
    station: str
    operator: str
    start_time: datetime          # naive, plant local time
    sample_rate_hz: float | None = None
    pinion_lot: str | None = None  # the pinion's lot (batch) if the bench records it, else None


@dataclass
class BenchRun:
    """One bench test of one gear set.

    ``columns`` has the canonical channel names of ``channels.CHANNEL_UNITS`` that the
    test records (always ``time``), in canonical units, the pinion angle
    unwrapped, plus ``stroke`` (0, 1, ... in time order) and ``direction`` (+1
    while the rack position grows, -1 while it falls), as numpy arrays of one
    length; ``data`` is the same as a data frame.
    """

    meta: BenchMeta
    columns: dict[str, np.ndarray]
    source: str = ""
    extra: dict[str, str] = field(default_factory=dict)

    @cached_property
    def data(self) -> pd.DataFrame:
        # Built on first use only: ingestion stores the arrays and never needs a frame,
        # whose construction cost as much as the Parquet encoding.
        return pd.DataFrame(self.columns, copy=False)

    @property
    def n_samples(self) -> int:
        return len(self.columns["time"])

    @property
    def duration_s(self) -> float:
        time = self.columns["time"]
        return float(time[-1] - time[0])


@dataclass
class CmmReport:
    """All racks of one CMM file, as the long table of ``CMM_COLUMNS``."""

    values: pd.DataFrame
    source: str = ""
    part_description: str | None = None
    #: What the reader left out or doubted without refusing the file (an unknown characteristic):
    #: each names the file and line; the ingest log and the run's summary keep them.
    warnings: tuple[str, ...] = ()
