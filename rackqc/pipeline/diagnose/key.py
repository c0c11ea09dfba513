"""What a stored diagnosis is a function of: the hash that says whether it is still current.

The diagnosis stage (:mod:`~rackqc.pipeline.diagnose.run`) stores it with every row and
skips a gear set whose hash is unchanged; the read side (``rackqc diagnose --serial``,
the Diagnose page) recomputes it to decide whether the stored report answers the
question. It lives in its own module, importing neither numpy nor scipy, so that the
read side's check costs nothing.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping

#: Part of every input hash: a change of the method or of the stage's rows makes everything due again.
#: diagnosis-4: each baseline's diagnosis holds the other baseline's prediction of the run, and the constant
#: gain is fitted without regression dilution and tested again with σ_s profiled; the second pass in the
#: CMM's frame runs only for a shift both channels agree on, nonlinear candidates are screened by their
#: tangent, and coloured noise is weighed under the slowest AR(1) noise the run allows (docs/diagnosis.md).
#: diagnosis-5: coloured noise is seen only where its variogram fit halves a flat one's, and every term
#: but the constant gain is weighed under it, the model-form ones too where it is clearly coloured.
#: diagnosis-6: a model-form term yields to a plug-in that explains as much χ², whatever its parameters.
#: diagnosis-7: the report keeps each channel's constant gain (the population's gain test reads it),
#: and the coloured noise's variogram models the line removed and the strokes' shared noise.
#: diagnosis-8: the coloured noise is read again each time terms are dropped as noise, and a pinion
#: error need repeat between revolutions only to within 5 % of its size beside the fits' errors.
RULES_VERSION = "diagnosis-8"
#: The baseline model versions (no effects) whose predictions of a run compete with each other: each
#: one's diagnosis gets the other's stored prediction of the same run as a model-form term.
BASELINES = ("analytical", "multibody")
#: What the hash holds for the other baseline when the store has no ok prediction of the run by it.
NO_OTHER = "none"


def other_baseline(version: str) -> str | None:
    """The baseline whose prediction competes with ``version``'s (None: ``version`` is no baseline)."""
    return next((b for b in BASELINES if b != version), None) if version in BASELINES else None


def effects_fingerprint() -> list[str]:
    """The effects a diagnosis chooses from, by name: a new plug-in makes every gear set due."""
    from rackqc.effects.registry import available_effects

    return sorted(available_effects())


def input_hash(prediction_hash: str, effects: list[str], cmm_uncertainty: dict[str, float] | None = None,
               other_prediction_hash: str | None = None) -> str:
    """sha256 of what a stored diagnosis is a function of: its baseline prediction's inputs (which
    name the report, the run, the design, the model version and the model's code), the effects,
    the stated uncertainty of the CMM that measured the rack, the input hash of the other baseline's
    prediction of the same run (:func:`other_baseline`; None: the store has none, :data:`NO_OTHER`),
    and :data:`RULES_VERSION`."""
    payload = json.dumps([RULES_VERSION, prediction_hash, effects, sorted((cmm_uncertainty or {}).items()),
                          other_prediction_hash or NO_OTHER], separators=(",", ":"))
    return hashlib.sha256(payload.encode()).hexdigest()


def why_stale(row: Mapping, latest_run_id: int | None, cmm_uncertainty: dict[str, float]) -> str:
    """Why a stored diagnosis row (``bench_run_id``, ``input_hash``, its prediction's
    ``prediction_hash`` and the other baseline's ``other_prediction_hash`` of the same run, None when
    there is none, as :func:`rackqc.read.queries.stored_diagnosis` reads them) is not the one of
    today's inputs, in words; "" when it is current. ``cmm_uncertainty``: U (k = 2) of the CMM that
    measured the rack, in the configuration read now."""
    if latest_run_id is None or row["bench_run_id"] != latest_run_id:
        return "it is of an earlier bench run than the latest"
    if row["input_hash"] != input_hash(row["prediction_hash"], effects_fingerprint(), cmm_uncertainty,
                                       row["other_prediction_hash"]):
        return ("its inputs have changed since (the prediction, the other model's prediction of the run, the "
                f"effects registered, the CMM's uncertainty or the diagnosis rules, now {RULES_VERSION})")
    return ""
