"""Bench CSV logs: ``# key: value`` header, ``name [unit]`` columns, comma-separated data.

UTF-8, LF. The header carries the TDMS root properties plus ``sample_rate_hz``;
then a ``time [s]`` column and the test's channels in the station's units.
Number formats copy the benches: time 3 decimals, rack position 4, pinion
angle 3, roll 5, torque 4, yoke travel and force 6 significant digits.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Mapping

import numpy as np

from rackqc.domain.channels import CHANNEL_UNITS
from rackqc.domain.records import BenchMeta
from rackqc.sample_data.writers._bench import channel_order, from_canonical, header

#: printf format of each column.
FORMATS = {"time": "%.3f", "rack_position": "%.4f", "pinion_angle": "%.3f", "rack_roll": "%.5f",
           "yoke_position": "%.6g", "rack_force": "%.6g", "pinion_torque": "%.4f"}


def write_bench_csv(path: str | Path, meta: BenchMeta, data: Mapping[str, np.ndarray],
                    rate_hz: float, units: Mapping[str, str] | None = None) -> Path:
    """Write one bench run.

    Parameters
    ----------
    data : channel name -> samples in canonical units (no ``time``: samples are
        1/rate_hz apart)
    units : channel -> unit the station writes it in, e.g. ``{"rack_roll":
        "arcmin", "yoke_position": "mm", "rack_force": "kN"}``; others canonical
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    units = dict(units or {})
    names = channel_order(meta.test, data)
    n = len(data[names[0]])
    columns = [np.arange(n) / rate_hz] + [from_canonical(data[c], c, units.get(c, CHANNEL_UNITS[c]))
                                          for c in names]
    labels = ["time [s]"] + [f"{c} [{units.get(c, CHANNEL_UNITS[c])}]" for c in names]
    head = [f"# {key}: {value}" for key, value in header(meta).items()]
    head += [f"# sample_rate_hz: {rate_hz:g}", ",".join(labels)]
    out = io.StringIO()
    out.write("\n".join(head) + "\n")
    np.savetxt(out, np.column_stack(columns), fmt=[FORMATS[c] for c in ["time", *names]],
               delimiter=",", newline="\n")
    path.write_bytes(out.getvalue().encode("utf-8"))
    return path
