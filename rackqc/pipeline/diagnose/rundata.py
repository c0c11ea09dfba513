"""What diagnosis reads of a bench run: its motion and its measured channels.

:class:`RunData` is deliberately small and typed, so a diagnosis can be fed
from a reader's :class:`~rackqc.domain.records.BenchRun`, from the store or
from a test, and never depends on a file format.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from rackqc.domain.channels import CHANNEL_UNITS, PREDICTED
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.records import BenchRun

#: Canonical channel name -> unit (the store's canonical units), for the predicted channels.
UNITS = {name: CHANNEL_UNITS[name] for name in PREDICTED}


@dataclass(frozen=True, eq=False)
class RunData:
    """One bench run as diagnosis sees it.

    gear_set: gear-set serial. test: ``rack_drive`` or ``pinion_drive``.
    kinematics: time, rack position, direction and (unwrapped) pinion angle
    per sample, as the bench recorded them. measured: canonical channel name
    (``yoke_position`` µm, ``rack_roll`` deg, ``rack_force`` N,
    ``pinion_torque`` N·m) -> samples, for the channels the test records.
    meta: text facts about the run for grouping a population (station,
    operator, day, serials, source file, ...).
    """

    gear_set: str
    test: str
    kinematics: Kinematics
    measured: Mapping[str, np.ndarray]
    meta: Mapping[str, str] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return len(self.kinematics.time_s)


def from_bench_run(run: BenchRun) -> RunData:
    """The diagnosis input of one :class:`BenchRun` (canonical units already)."""
    data = run.columns
    kin = Kinematics.of_samples(data)
    measured = {name: np.asarray(data[name], dtype=float) for name in PREDICTED if name in data}
    m = run.meta
    meta = {"rack_serial": m.rack_serial, "pinion_serial": m.pinion_serial, "product": m.product,
            "station": m.station, "operator": m.operator, "start_time": m.start_time.isoformat(),
            "day": m.start_time.date().isoformat(), "source": run.source}
    return RunData(gear_set=m.gear_set_serial, test=m.test, kinematics=kin, measured=measured, meta=meta)
