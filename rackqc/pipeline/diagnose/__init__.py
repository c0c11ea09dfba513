"""Diagnosis: where the baseline fails on a bench run, and which physical effect is missing.

Pure functions from data to data, one short module per step:

- :mod:`~rackqc.pipeline.diagnose.rundata`: :class:`RunData`, :func:`from_bench_run`;
- :mod:`~rackqc.pipeline.diagnose.residuals`: measured − predicted after one offset per file and channel;
- :mod:`~rackqc.pipeline.diagnose.noise`: the noise floor (sensor noise, CMM scatter through the model);
- :mod:`~rackqc.pipeline.diagnose.domains`: the residual per tooth space, by stroke, in time,
  over the pinion angle, as order spectra;
- :mod:`~rackqc.pipeline.diagnose.problem`, :mod:`~rackqc.pipeline.diagnose.gls`, :mod:`~rackqc.pipeline.diagnose.fit`:
  effects fitted to the residual inside their bounds;
- :mod:`~rackqc.pipeline.diagnose.selection`: forward selection by BIC, plausibility;
- :mod:`~rackqc.pipeline.diagnose.structure`: structure no candidate explains;
- :mod:`~rackqc.pipeline.diagnose.diagnosis`: :func:`diagnose` -> :class:`Diagnosis`;
- :mod:`~rackqc.pipeline.diagnose.population`: :func:`diagnose_population`;
- :mod:`~rackqc.pipeline.diagnose.validation`: :func:`out_of_sample_error`.

The method, its assumptions and its limits: ``docs/diagnosis.md``.
"""

from rackqc.domain.kinematics import mesh_phase
from rackqc.pipeline.diagnose.diagnosis import ChannelReport, Diagnosis, diagnose
from rackqc.pipeline.diagnose.domains import (
    order_spectrum,
    per_space,
    stroke_difference,
    synchronous_average,
    time_spectrum,
    time_trend,
)
from rackqc.pipeline.diagnose.noise import NoiseModel, sensor_noise
from rackqc.pipeline.diagnose.population import PopulationSummary, diagnose_population
from rackqc.pipeline.diagnose.residuals import raw_residuals, residuals
from rackqc.pipeline.diagnose.rundata import RunData, from_bench_run
from rackqc.pipeline.diagnose.validation import out_of_sample_error

__all__ = [
    "ChannelReport", "Diagnosis", "NoiseModel", "PopulationSummary", "RunData", "diagnose", "diagnose_population",
    "from_bench_run", "mesh_phase", "order_spectrum", "out_of_sample_error", "per_space", "raw_residuals", "residuals",
    "sensor_noise", "stroke_difference", "synchronous_average", "time_spectrum", "time_trend",
]
