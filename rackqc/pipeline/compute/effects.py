"""Model versions with effects: a baseline plus effects fitted to each run, scored out of sample.

A version such as ``analytical+pinion_runout`` predicts a run with its model,
then fits the effects' parameters to that run's residual (rackqc.pipeline.diagnose).
The stored prediction is the baseline plus the effects fitted on the whole run;
the stored model error is **not** that fit's in-sample RMS, which would fall
with any added freedom, but the out-of-sample RMS of
:func:`rackqc.pipeline.diagnose.out_of_sample_error`: parameters and offsets fitted on
one fold of interleaved rack-pitch blocks, the error measured on the other,
both ways round. :data:`PARAMS_SOURCE` says so in the version's row.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from rackqc.domain.channels import CHANNELS, PREDICTED
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.prediction import Prediction
from rackqc.pipeline.compute.versions import VersionSpec
from rackqc.pipeline.diagnose import RunData, out_of_sample_error
from rackqc.pipeline.diagnose.diagnosis import prepare
from rackqc.pipeline.diagnose.fit import fit_model

PARAMS_SOURCE = ("fitted per bench run; the stored model error is out of sample "
                 "(rackqc.pipeline.diagnose.validation: 2-fold interleaved rack-pitch blocks, "
                 "parameters and offsets fitted on one fold, error on the other)")


class UnknownEffect(ValueError):
    """An effect name no registry source has; the message lists those it has."""


def effects_version(base: VersionSpec, effects: Sequence[str]) -> VersionSpec:
    """``<model>+<effect>+...``: the baseline ``base`` with ``effects`` fitted per run."""
    from rackqc.effects.registry import available_effects

    known = available_effects()
    unknown = [e for e in effects if e not in known]
    if unknown:
        raise UnknownEffect(f"unknown effect {', '.join(unknown)} (known: {', '.join(sorted(known))}; "
                            "see rackqc effects list)")
    return VersionSpec(name="+".join([base.model, *effects]), model=base.model, effects=tuple(effects),
                       params_source=PARAMS_SOURCE)


@dataclass(frozen=True, eq=False)
class WithEffects:
    """A prediction with effects added (``channels()`` as a Prediction has), and its out-of-sample error."""

    predicted: Mapping[str, np.ndarray]
    oos_rms: Mapping[str, float]         # canonical channel -> out-of-sample RMS, channel units

    def channels(self) -> dict[str, np.ndarray]:
        return dict(self.predicted)


def add_effects(samples: pd.DataFrame, kin: Kinematics, test: str, serial: str, product: Product,
                rack: RackGeometry, baseline: Prediction, effects: Sequence[str]) -> WithEffects:
    """The run's baseline plus ``effects`` fitted to it, and the out-of-sample error of that."""
    measured = {c: samples[c].to_numpy(float) for c in PREDICTED if c in samples}
    run = RunData(serial, test, kin, measured)
    problem = prepare(run, product, rack, baseline, list(effects))
    names = list(problem.terms)
    fit = fit_model(problem, names)
    predicted = {c: np.asarray(v, float).copy() for c, v in baseline.channels().items()}
    for name in names:
        for channel, part in problem.terms[name].contribution(fit.values[name]).items():
            predicted[channel] = predicted[channel] + np.nan_to_num(np.asarray(part, float))
    short = {CHANNELS[c].short: c for c in PREDICTED}
    oos = out_of_sample_error(run, product, rack, baseline, names)
    return WithEffects(predicted, {short[s]: v for s, v in oos.items()})
