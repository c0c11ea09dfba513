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

from importlib import import_module

#: Public name -> the module that defines it. Loaded on first use (PEP 562), so that importing
#: one step (``rackqc.pipeline.diagnose.key`` for a stored report's hash) does not import every
#: step and scipy.optimize (0.4-0.9 s of a command's start).
_WHERE = {
    "mesh_phase": "rackqc.domain.kinematics",
    "ChannelReport": ".diagnosis", "Diagnosis": ".diagnosis", "diagnose": ".diagnosis",
    "order_spectrum": ".domains", "per_space": ".domains", "stroke_difference": ".domains",
    "synchronous_average": ".domains", "time_spectrum": ".domains", "time_trend": ".domains",
    "NoiseModel": ".noise", "sensor_noise": ".noise",
    "PopulationSummary": ".population", "diagnose_population": ".population",
    "raw_residuals": ".residuals", "residuals": ".residuals",
    "RunData": ".rundata", "from_bench_run": ".rundata",
    "out_of_sample_error": ".validation",
}


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(_WHERE[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])


__all__ = [
    "ChannelReport", "Diagnosis", "NoiseModel", "PopulationSummary", "RunData", "diagnose", "diagnose_population",
    "from_bench_run", "mesh_phase", "order_spectrum", "out_of_sample_error", "per_space", "raw_residuals", "residuals",
    "sensor_noise", "stroke_difference", "synchronous_average", "time_spectrum", "time_trend",
]
