"""Out-of-sample error: does adding an effect predict data it was not fitted to?

Effect parameters *and* the channel offsets are fitted on one half of the run
and the error is measured on the other. The halves are interleaved blocks of
rack position, one rack pitch wide, each holding both strokes:

- both halves see both strokes, so a direction-dependent effect stays
  identifiable against the free per-file offset (a split by stroke would leave
  each half one direction, where friction *is* an offset);
- both halves span the whole stroke and, the pinion having an odd number of
  rack pitches per revolution for the usual tooth counts, every pinion tooth,
  so position- and pinion-locked effects are fitted over the same range they
  are scored on;
- the per-space CMM error of a test block is not predictable from the
  training blocks, so an effect flexible enough to follow it (one value per
  space, say) fits the training half and fails on the test half: it cannot
  fake a fall.

Each block is scored once (2-fold, both ways round); the result is the RMS over
all scored samples, per channel.
"""

from __future__ import annotations

import os
from typing import Iterable, Mapping, Sequence

import numpy as np

from rackqc.domain.channels import SHORT_NAMES
from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.prediction import Prediction
from rackqc.pipeline.diagnose.candidates import EffectSpec
from rackqc.pipeline.diagnose.consistency import BLOCK_PITCHES, held_out_rms, position_folds
from rackqc.pipeline.diagnose.diagnosis import prepare
from rackqc.pipeline.diagnose.rundata import RunData


def out_of_sample_error(run_data: RunData, product: Product, rack: RackGeometry,
                        baseline: Prediction | Mapping[str, np.ndarray], effects: Iterable[EffectSpec],
                        plugins: Sequence[str | os.PathLike] | None = None) -> dict[str, float]:
    """Per channel (short names, channel units): RMS residual on held-out blocks (module docstring).

    ``effects``: the effects to fit (names, classes or instances); an empty
    list gives the baseline's own out-of-sample error (offsets only).
    """
    problem = prepare(run_data, product, rack, baseline, list(effects), plugins)
    folds = position_folds(run_data.kinematics.rack_position_mm, BLOCK_PITCHES * product.transverse_pitch_mm)
    return {SHORT_NAMES[c]: v for c, v in held_out_rms(problem, list(problem.terms), folds).items()}
