"""rackqc: predict, check and understand the quality of rack-and-pinion steering gears.

The packages are floors, each importing only those below it (docs/architecture.md):
:mod:`rackqc.domain` and :mod:`rackqc.config` (what a product, a record, a channel is),
:mod:`rackqc.db`, :mod:`rackqc.physics`, :mod:`rackqc.effects`, :mod:`rackqc.sample_data`,
:mod:`rackqc.pipeline` (the nightly stages), :mod:`rackqc.read` (what the store says),
:mod:`rackqc.cli` and, on top, :mod:`rackqc.dashboard`.
"""

__version__ = "0.1.0"
