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
RULES_VERSION = "diagnosis-3"


def effects_fingerprint() -> list[str]:
    """The effects a diagnosis chooses from, by name: a new plug-in makes every gear set due."""
    from rackqc.effects.registry import available_effects

    return sorted(available_effects())


def input_hash(prediction_hash: str, effects: list[str], cmm_uncertainty: dict[str, float] | None = None) -> str:
    """sha256 of what a stored diagnosis is a function of: its baseline prediction's inputs (which
    name the report, the run, the design, the model version and the model's code), the effects,
    the stated uncertainty of the CMM that measured the rack, and :data:`RULES_VERSION`."""
    payload = json.dumps([RULES_VERSION, prediction_hash, effects, sorted((cmm_uncertainty or {}).items())],
                         separators=(",", ":"))
    return hashlib.sha256(payload.encode()).hexdigest()


def why_stale(row: Mapping, latest_run_id: int | None, cmm_uncertainty: dict[str, float]) -> str:
    """Why a stored diagnosis row (``bench_run_id``, ``input_hash`` and its prediction's
    ``prediction_hash``, as :func:`rackqc.read.queries.stored_diagnosis` reads it) is not the one of
    today's inputs, in words; "" when it is current. ``cmm_uncertainty``: U (k = 2) of the CMM that
    measured the rack, in the configuration read now."""
    if latest_run_id is None or row["bench_run_id"] != latest_run_id:
        return "it is of an earlier bench run than the latest"
    if row["input_hash"] != input_hash(row["prediction_hash"], effects_fingerprint(), cmm_uncertainty):
        return ("its inputs have changed since (the prediction, the effects registered, the CMM's uncertainty "
                f"or the diagnosis rules, now {RULES_VERSION})")
    return ""
