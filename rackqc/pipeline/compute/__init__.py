"""The compute stage: every bench run predicted from its rack's CMM report, by every model version.

Functions from data to data, one short module per step:

- :mod:`~rackqc.pipeline.compute.models`: the registry of models, imported lazily;
- :mod:`~rackqc.pipeline.compute.versions`: model versions (configurations) and their rows;
- :mod:`~rackqc.pipeline.compute.inputs`: which runs to predict from which report, the input hash, loading;
- :mod:`~rackqc.pipeline.compute.predict`: checks, the stored layout, summaries and model error of one run;
- :mod:`~rackqc.pipeline.compute.worker`: one gear set's predictions, in any process;
- :mod:`~rackqc.pipeline.compute.run`: :func:`compute`, the incremental, parallel batch.

What is computed when, and how errors are reported: ``docs/models.md``, "Compute stage".
"""

from rackqc.pipeline.compute.run import EXIT_PREDICTION_ERRORS, ComputeSummary, compute, versions_for

__all__ = ["EXIT_PREDICTION_ERRORS", "ComputeSummary", "compute", "versions_for"]
