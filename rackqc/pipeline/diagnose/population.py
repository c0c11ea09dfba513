"""A population of diagnoses: which effects are missing how often, and how their parameters spread.

Pinion-locked parameters (a runout phase, per-tooth values) are in each
file's own pinion-angle frame; across files only their sizes compare, which is
why every effect also gets ``size``: the RMS of its amplitude parameters when
they share one unit (the eccentricity of a runout, the RMS of a per-tooth
pattern).

The population also knows what physics allows (issue 13, part 4): pinion errors are independent
from pinion to pinion, and each pinion is in one gear set. A pinion-locked effect concluded in
most gear sets of a group (share ≥ :data:`MOST`, at least :data:`MIN_SETS`) whose size hardly
varies (coefficient of variation below :data:`STEADY_CV`: independent pinions' runouts and
patterns spread far more) is what a baseline model error looks like, the same shortfall of the
model showing up on every gear set; the group's ``warnings`` say so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from rackqc.effects.builtin import BUILTIN_EFFECTS
from rackqc.effects.pinion_locked import PinionLockedEffect
from rackqc.pipeline.diagnose.diagnosis import Diagnosis

Report = Diagnosis | Mapping | str
Grouping = str | Callable[[dict], Any] | Mapping[str, Any] | None
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
#: A pinion-locked effect concluded in at least this share of a group's gear sets ...
MOST = 0.6
#: ... of at least this many ...
MIN_SETS = 5
#: ... with a size whose coefficient of variation is below this is flagged as a probable model error.
STEADY_CV = 0.25
PINION_LOCKED = frozenset(n for n, e in BUILTIN_EFFECTS.items() if issubclass(e, PinionLockedEffect))


@dataclass(frozen=True, eq=False)
class PopulationSummary:
    """Per group: number of gear sets, how often each effect is missing, the distribution of its parameters.

    ``params``: long table (group, gear_set, effect, param, value), one row per
    fitted parameter of an effect concluded missing, for plots of the spread.
    """

    groups: tuple[dict, ...]
    params: pd.DataFrame

    def to_dict(self) -> dict:
        return {"groups": list(self.groups)}


def diagnose_population(reports: Iterable[Report], by: Grouping = None) -> PopulationSummary:
    """Aggregate diagnoses (Diagnosis objects, their ``to_dict()`` data or ``to_json()`` text).

    by: None (one group), a key looked up in the report and then in its
    ``meta`` (e.g. ``"station"``, ``"day"``), a mapping gear set -> group (e.g.
    pinion batch) or a function of the report's dict.
    """
    rows, sizes, per_group = [], [], {}
    for report in reports:
        d = _as_dict(report)
        group = _group_of(d, by)
        per_group.setdefault(group, []).append(d)
        for c in d["candidates"]:
            if c["effect"] in d["missing"]:
                rows += [(group, d["gear_set"], c["effect"], p, v) for p, v in c["params"].items()]
                size = _size(c)
                if size is not None:
                    rows.append((group, d["gear_set"], c["effect"], "size", size))
    params = pd.DataFrame(rows, columns=["group", "gear_set", "effect", "param", "value"])
    groups = tuple(_summarise(group, ds, params[params["group"] == group]) for group, ds in per_group.items())
    return PopulationSummary(groups, params)


def _as_dict(report: Report) -> dict:
    if isinstance(report, Diagnosis):
        return report.to_dict()
    return json.loads(report) if isinstance(report, str) else dict(report)


def _group_of(d: dict, by: Grouping):
    if by is None:
        return "all"
    if callable(by):
        return by(d)
    if isinstance(by, Mapping):
        return by.get(d["gear_set"])
    return d[by] if by in d else d.get("meta", {}).get(by)


def _size(candidate: dict) -> float | None:
    """RMS of the amplitude parameters when they share one unit, else None."""
    amps = candidate.get("amplitude_params") or []
    units = {candidate.get("units", {}).get(a) for a in amps}
    values = [candidate["params"][a] for a in amps if candidate["params"].get(a) is not None]
    if not values or len(units) != 1:
        return None
    return float(np.sqrt(np.mean(np.square(values))))


def _summarise(group, ds: list[dict], params: pd.DataFrame) -> dict:
    n = len(ds)
    effects = {}
    for d in ds:
        for name in d["missing"]:
            effects[name] = effects.get(name, 0) + 1
    structured = {}
    for d in ds:
        for u in d["unexplained"]:
            key = f"{u['channel']}:{u.get('domain', '')}"
            structured[key] = structured.get(key, 0) + 1
    out = []
    for name, count in sorted(effects.items(), key=lambda kv: -kv[1]):
        table = params[params["effect"] == name]
        out.append({"effect": name, "missing_count": count, "missing_share": count / n,
                    "params": {p: _distribution(v["value"].to_numpy(float)) for p, v in table.groupby("param")}})
    return {"group": group, "n_sets": n, "none_missing": sum(1 for d in ds if not d["missing"]),
            "effects": out, "unexplained": dict(sorted(structured.items(), key=lambda kv: -kv[1])),
            "warnings": physics_warnings(out, n)}


def physics_warnings(effects: list[dict], n_sets: int) -> list[dict]:
    """Pinion-locked effects concluded as a model error would be (module docstring), in words."""
    out = []
    for e in effects:
        size = e["params"].get("size")
        if e["effect"] not in PINION_LOCKED or size is None or n_sets < MIN_SETS or e["missing_share"] < MOST:
            continue
        cv = size["std"] / abs(size["mean"]) if size["mean"] else float("inf")
        if cv < STEADY_CV:
            out.append({"effect": e["effect"], "kind": "probable_model_error", "missing_share": e["missing_share"],
                        "size_cv": cv, "description": (
                            f"{e['effect']} is concluded in {100 * e['missing_share']:.0f} % of {n_sets} gear sets "
                            f"with nearly the same size (spread {100 * cv:.0f} % of its mean): pinions are independent, "
                            "their errors are not; probably the baseline model, not the pinions")})
    return out


def _distribution(values: np.ndarray) -> dict:
    q = np.quantile(values, QUANTILES)
    return {"n": int(len(values)), "mean": float(values.mean()), "std": float(values.std(ddof=1)) if len(values) > 1
            else 0.0, "min": float(values.min()), "max": float(values.max()),
            **{f"p{int(round(100 * k)):02d}": float(v) for k, v in zip(QUANTILES, q)}}
