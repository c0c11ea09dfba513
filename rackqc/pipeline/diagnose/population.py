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

And it sees what no single run can: a gain on the prediction. One run's constant gain has a standard
error of about 3 % on the roll and 5 % on the yoke travel on the sample plant (the CMM's per-space
scatter is most of what a gain moves), so a baseline 5-10 % off in gain is 1-4 σ in each run and is not concluded there. Over a
group's gear sets the fitted gains of a right baseline scatter as their standard errors say (z = g/σ,
Σz² is χ² with n degrees of freedom; their weighted mean is within its own error of 0); a wrong one
makes them scatter wider or sit off zero. :func:`gain_warnings` tests both per channel, over the gear
sets whose run shows nothing on that channel, and warns when chance would give what is seen with
probability below :data:`GAIN_P`. A run that shows the gain itself (or anything else on the channel)
reports it in its own report and is left out here: so a station whose gains are large enough for each
run to show them gets those runs' findings, not a population warning. The gain is fitted under white
noise (it is not weighed under coloured noise); strong coloured noise would widen its scatter, which the
rates of docs/diagnosis.md measure (no station warning under the coloured-noise rows).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pandas as pd
from scipy import special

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
#: A group's gains (at least MIN_SETS) are flagged when chance gives their scatter or mean below this.
GAIN_P = 1e-4
#: The channels the gain test reads (the report's short names), in the warnings' words.
GAIN_CHANNELS = {"yoke": "yoke travel", "roll": "roll"}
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
            "warnings": physics_warnings(out, n) + gain_warnings(ds)}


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


def gain_warnings(ds: list[dict]) -> list[dict]:
    """Per channel, a gain of the baseline the group's runs show together and none alone (module docstring).

    Each report's constant gain is its ``gains[<channel>]`` (g and its standard error,
    :attr:`Diagnosis.gains`); a gear set whose run reports structure or a concluded effect on that
    channel is left out.
    """
    out = []
    for channel, label in GAIN_CHANNELS.items():
        g, se = _gains(ds, channel)
        n = len(g)
        if n < MIN_SETS:
            continue
        z = g / se
        weight = 1.0 / se ** 2
        mean = float(np.sum(weight * g) / np.sum(weight))
        mean_se = float(1.0 / np.sqrt(np.sum(weight)))
        # χ²_n's and the normal's upper tails, from scipy.special (scipy.stats costs ~1 s to import)
        p_scatter = float(special.gammaincc(n / 2.0, np.sum(z ** 2) / 2.0))
        p_mean = float(special.erfc(abs(mean) / mean_se / np.sqrt(2.0)))
        if min(p_scatter, p_mean) >= GAIN_P:
            continue
        rms_z = float(np.sqrt(np.mean(z ** 2)))
        # The RMS of g beyond what the standard errors explain, about zero (the mean included).
        excess = float(np.sqrt(max(np.mean(g ** 2 - se ** 2), 0.0)))
        p = min(p_scatter, p_mean)
        chance = f"p = {p:.0e}" if p > 1e-300 else "p < 1e-300"
        out.append({"effect": f"gain on the {label}", "kind": "model_gain", "channel": channel, "n_sets": n,
                    "gain_mean": mean, "gain_mean_stderr": mean_se, "gain_rms_excess": excess, "rms_z": rms_z,
                    "p_scatter": p_scatter, "p_mean": p_mean, "description": (
                        f"the {label} follows the prediction with a gain that is off beyond what each run's "
                        f"CMM allows: over {n} gear sets whose runs alone show nothing on the {label}, the "
                        f"gains (1 + g) average {1 + mean:.3f} ± {mean_se:.3f} and scatter {rms_z:.1f}× their "
                        f"standard errors (about ±{100 * excess:.0f} % beyond them; chance: {chance}): "
                        "probably the baseline model, too small to show in one run")})
    return out


def _gains(ds: list[dict], channel: str) -> tuple[np.ndarray, np.ndarray]:
    """(g, σ of g) of the channel's constant gain over the reports whose run shows nothing on it."""
    pairs = []
    for d in ds:
        shows = any(u["channel"] == channel for u in d.get("unexplained", [])) or any(
            channel in c.get("channels", ()) for c in d["candidates"] if c["effect"] in d["missing"])
        gain = d.get("gains", {}).get(channel)
        if shows or gain is None:
            continue
        g, se = gain.get("g"), gain.get("stderr")
        if g is not None and se is not None and np.isfinite(g) and np.isfinite(se) and se > 0:
            pairs.append((g, se))
    values = np.array(pairs, float).reshape(-1, 2)
    return values[:, 0], values[:, 1]


def _distribution(values: np.ndarray) -> dict:
    q = np.quantile(values, QUANTILES)
    return {"n": int(len(values)), "mean": float(values.mean()), "std": float(values.std(ddof=1)) if len(values) > 1
            else 0.0, "min": float(values.min()), "max": float(values.max()),
            **{f"p{int(round(100 * k)):02d}": float(v) for k, v in zip(QUANTILES, q)}}
