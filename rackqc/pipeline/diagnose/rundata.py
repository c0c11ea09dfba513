"""What diagnosis reads of a bench run: its motion and its measured channels.

:class:`RunData` is deliberately small and typed, so a diagnosis can be fed
from a reader's :class:`~rackqc.domain.records.BenchRun`, from the store or
from a test, and never depends on a file format.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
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
    measured = measured_channels(data)
    m = run.meta
    meta = {"rack_serial": m.rack_serial, "pinion_serial": m.pinion_serial, "product": m.product,
            "station": m.station, "operator": m.operator, "start_time": m.start_time.isoformat(),
            "day": m.start_time.date().isoformat(), "source": run.source}
    return RunData(gear_set=m.gear_set_serial, test=m.test, kinematics=kin, measured=measured, meta=meta)


def measured_channels(columns) -> dict[str, np.ndarray]:
    """The predicted channels a run recorded (canonical name -> samples, canonical units)."""
    return {name: np.asarray(columns[name], dtype=float) for name in PREDICTED if name in columns}


def stored_run_data(gear_set: str, test: str, kinematics: Kinematics, measured: Mapping[str, np.ndarray],
                    station: str, operator: str, started_at: datetime, batch: str | float | None,
                    rack_serial: str) -> RunData:
    """The diagnosis input of a stored bench run (the diagnosis stage's and the read side's one way).

    batch: the CMM report's batch; a report without one reads None, or NaN when loaded beside
    reports with one (pandas' str dtype), and either is the group "(none)" of a population."""
    no_batch = batch is None or (isinstance(batch, float) and math.isnan(batch)) or batch == ""
    meta = {"station": station, "operator": operator, "day": started_at.date().isoformat(),
            "batch": "(none)" if no_batch else str(batch), "rack_serial": rack_serial}
    return RunData(gear_set, test, kinematics, dict(measured), meta)
