"""NI TDMS bench logs, written the way the plant's DAQ writes them.

One segment: root properties (the header keys, ``start_time`` ISO 8601), a
group ``Bench`` without properties, and per channel float64 samples with
``unit_string`` and the waveform properties ``wf_increment`` (s),
``wf_start_offset`` (0.0 s) and ``wf_start_time`` (the run start). There is no
time channel: time comes from the waveform properties.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

from rackqc.domain.channels import CHANNEL_UNITS, TDMS_NAMES
from rackqc.domain.channels import TDMS_GROUP as GROUP
from rackqc.domain.records import BenchMeta
from rackqc.sample_data.writers._bench import channel_order, from_canonical, header


def write_bench_tdms(path: str | Path, meta: BenchMeta, data: Mapping[str, np.ndarray],
                     rate_hz: float, units: Mapping[str, str] | None = None) -> Path:
    """Write one bench run.

    Parameters
    ----------
    data : channel name (``rack_roll``, ...) -> samples in canonical units
        (no ``time``: the samples are 1/rate_hz apart from ``meta.start_time``)
    units : channel -> unit to write it in (default: canonical, as the
        plant's DAQ does)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    units = dict(units or {})
    start = np.datetime64(meta.start_time, "us")
    objects = [RootObject(header(meta)), GroupObject(GROUP)]
    for channel in channel_order(meta.test, data):
        unit = units.get(channel, CHANNEL_UNITS[channel])
        properties = {"unit_string": unit, "wf_increment": 1.0 / rate_hz,
                      "wf_start_offset": 0.0, "wf_start_time": start}
        objects.append(ChannelObject(GROUP, TDMS_NAMES[channel],
                                     from_canonical(data[channel], channel, unit), properties=properties))
    with TdmsWriter(path) as writer:
        writer.write_segment(objects)
    return path
