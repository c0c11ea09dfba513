"""What diagnosis reads of a bench run: its motion and its measured channels.

:class:`RunData` is deliberately small and typed, so a diagnosis can be fed
from a reader's :class:`~rackqc.domain.records.BenchRun`, from the store or
from a test, and never depends on a file format.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.records import CHANNEL_UNITS, BenchRun
from rackqc.physics.prediction import CHANNELS

#: Canonical channel name -> the short name of the diagnosis report.
SHORT_NAMES = {"yoke_position": "yoke", "rack_roll": "roll", "rack_force": "force", "pinion_torque": "torque"}
#: Canonical channel name -> unit (the store's canonical units).
UNITS = {name: CHANNEL_UNITS[name] for name in CHANNELS}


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
    data = run.data
    column = lambda name: data[name].to_numpy(dtype=float)  # noqa: E731
    n = len(data)
    kin = Kinematics(time_s=column("time"), rack_position_mm=column("rack_position"),
                     direction=data["direction"].to_numpy(dtype=int),
                     pinion_angle_deg=column("pinion_angle") if "pinion_angle" in data else np.full(n, np.nan))
    measured = {name: column(name) for name in CHANNELS if name in data}
    m = run.meta
    meta = {"rack_serial": m.rack_serial, "pinion_serial": m.pinion_serial, "product": m.product,
            "station": m.station, "operator": m.operator, "start_time": m.start_time.isoformat(),
            "day": m.start_time.date().isoformat(), "source": run.source}
    return RunData(gear_set=m.gear_set_serial, test=m.test, kinematics=kin, measured=measured, meta=meta)
