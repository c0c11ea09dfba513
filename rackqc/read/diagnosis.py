"""The diagnose and models pages' computations, from a gear set to plottable data.

Thin on purpose: every number comes from :mod:`rackqc.pipeline.diagnose` (residuals,
fits, out-of-sample error, spectra, population summaries); this module only
feeds it a gear set from the store and shapes what comes back for the figures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from rackqc.db.models import DIAGNOSIS_GAIN_COLUMNS
from rackqc.domain.channels import SHORT_NAMES, BenchTest, compound_symbol
from rackqc.pipeline.diagnose import (
    RunData,
    diagnose,
    diagnose_population,
    order_spectrum,
    out_of_sample_error,
    synchronous_average,
)
from rackqc.pipeline.diagnose.diagnosis import prepare
from rackqc.pipeline.diagnose.population import GAIN_CHANNELS
from rackqc.pipeline.diagnose.fit import fit_model, model_residuals
from rackqc.pipeline.diagnose.rundata import stored_run_data
from rackqc.pipeline.diagnose.selection import DELTA_BIC_THRESHOLD
from rackqc.read.gearset import ANALYTICAL, MULTIBODY, WITH_EFFECTS, GearSetView, align, analytical, multibody

#: The run diagnosis reads: the rack drive has both strokes and every pinion angle.
TEST = BenchTest.RACK_DRIVE


def run_data(view: GearSetView, test: str = TEST) -> RunData:
    """The diagnosis input of the gear set's latest ``test`` run, as the diagnosis stage builds it."""
    run = view.runs[test]
    return stored_run_data(view.info["serial"], test, run.kinematics, run.measured(), run.station, run.operator,
                           run.started_at, view.report.get("batch"), view.info["rack_serial"])


def model_baseline(view: GearSetView, model: str = ANALYTICAL, test: str = TEST) -> dict[str, np.ndarray]:
    """The run's prediction by ``model`` with the model's own zero: what effects are fitted to.

    Not the aligned prediction the pages plot: an effect that multiplies the baseline (a gain) would
    multiply the file's arbitrary zero too; the offsets are nuisance parameters of the fit instead.
    The stored prediction when the view has one, else the model run here (and kept in the view, the
    aligned one beside it for display; marked computed, so :func:`stored_other` never takes it for a
    stored one).
    """
    run = view.runs[test]
    if model not in run.baselines:
        if model not in (ANALYTICAL, MULTIBODY):
            raise ValueError(f"unknown model {model!r}: the models are {ANALYTICAL!r} and {MULTIBODY!r}")
        run.baselines[model] = multibody(view.product, view.rack, run.kinematics, test) if model == MULTIBODY \
            else analytical(view.product, view.rack, run.kinematics)
        run.predictions.setdefault(model, align(run.measured(), run.baselines[model]))
        run.computed.add(model)
    return run.baselines[model]


def stored_other(view: GearSetView, model: str = ANALYTICAL, test: str = TEST
                 ) -> tuple[str, dict[str, np.ndarray]] | None:
    """(name, channels) of the other baseline's stored prediction of the run, which the diagnosis stage
    passes as ``other_prediction`` to ``model``'s diagnosis (rackqc.pipeline.diagnose.key.other_baseline);
    None when the store has none. Never a model run here: the stage diagnoses without it then too."""
    from rackqc.pipeline.diagnose.key import other_baseline

    run, other = view.runs[test], other_baseline(model)
    if other is None or other not in run.baselines or other in run.computed:
        return None
    return other, run.baselines[other]


def diagnosis_report(view: GearSetView, test: str = TEST) -> dict:
    """The diagnosis of the run against every registered effect, as :meth:`Diagnosis.to_dict`: the
    analytical baseline, with the multibody prediction competing when the store has it (as the
    diagnosis stage diagnoses, so a recomputed report is the stored one's)."""
    other = stored_other(view, ANALYTICAL, test)
    return diagnose(run_data(view, test), view.product, view.rack, model_baseline(view, ANALYTICAL, test),
                    other_prediction=other[1] if other else None, other_model=other[0] if other else "").to_dict()


@dataclass(frozen=True, eq=False)
class Switched:
    """The run's residuals and out-of-sample error with no effect and with ``effects`` switched on.

    residual_before/after: per channel (canonical name), at ``rows`` of the run, after the fitted
    offsets (and the fitted effects, for after). oos_*: per channel (short name), channel units.
    """

    effects: tuple[str, ...]
    rows: dict[str, np.ndarray]
    residual_before: dict[str, np.ndarray]
    residual_after: dict[str, np.ndarray]
    oos_before: dict[str, float]
    oos_after: dict[str, float]
    params: dict[str, dict[str, float]]
    contributions: dict[str, np.ndarray]


def switch(view: GearSetView, effects: Sequence[str], test: str = TEST) -> Switched:
    """Fit ``effects`` to the run and score them out of sample against the baseline."""
    rd, baseline = run_data(view, test), model_baseline(view, ANALYTICAL, test)
    problem = prepare(rd, view.product, view.rack, baseline, list(effects))
    names = list(problem.terms)
    before, after = fit_model(problem, []), fit_model(problem, names)
    contributions: dict[str, np.ndarray] = {}
    for name in names:
        for channel, part in problem.terms[name].contribution(after.values[name]).items():
            contributions[channel] = contributions.get(channel, 0.0) + np.asarray(part, float)
    oos_before = out_of_sample_error(rd, view.product, view.rack, baseline, [])
    oos_after = out_of_sample_error(rd, view.product, view.rack, baseline, names) if names else oos_before
    return Switched(tuple(names), {c: ch.rows for c, ch in problem.channels.items()},
                    model_residuals(problem, before), model_residuals(problem, after), oos_before, oos_after,
                    {n: after.fits[n].params for n in names}, contributions)


def with_effects(view: GearSetView, switched: Switched, test: str = TEST) -> dict[str, np.ndarray]:
    """The analytical prediction plus the fitted effects, zeros aligned as every prediction shown."""
    predicted = {c: np.asarray(v, float) + switched.contributions.get(c, 0.0)
                 for c, v in model_baseline(view, ANALYTICAL, test).items()}
    return align(view.runs[test].measured(), predicted)


def add_effects_prediction(view: GearSetView, effects: Sequence[str], test: str = TEST) -> Switched:
    """Fit ``effects`` and add the result to the run's predictions as :data:`WITH_EFFECTS`."""
    switched = switch(view, effects, test)
    view.runs[test].predictions[WITH_EFFECTS] = with_effects(view, switched, test)
    return switched


def angle_domain(view: GearSetView, switched: Switched, channel: str, test: str = TEST) -> dict:
    """Residual against pinion angle, its synchronous averages and order spectra, before and after."""
    kin = view.runs[test].kinematics
    rows = switched.rows[channel]
    angle, direction = kin.pinion_angle_deg[rows], kin.direction[rows]
    out = {"angle": angle, "before": switched.residual_before[channel],
           "after": switched.residual_after[channel] if switched.effects else None, "averages": {}, "spectra": {}}
    for name in ("before", "after"):
        values = out[name]
        if values is None:
            continue
        centres, means, _ = synchronous_average(values, angle)
        out["averages"][name] = (centres, means)
        spectrum = order_spectrum(values, angle, direction, 360.0)
        out["spectra"][name] = (spectrum.frequency, spectrum.amplitude)
    return out


def candidates_table(report: dict) -> pd.DataFrame:
    """The ranked candidates of a diagnosis: effect, verdict, explained fraction, ΔBIC, parameters."""
    rows = []
    threshold = report.get("method", {}).get("threshold", DELTA_BIC_THRESHOLD)
    for c in report["candidates"]:
        units = c.get("units", {})
        params = ", ".join(f"{k} = {v:.3g} {compound_symbol(units.get(k, ''))}".strip() for k, v in c["params"].items()
                           if v is not None)
        rows.append({"effect": c["effect"], "channels": c["channel"],
                     "missing": "yes" if c["effect"] in report["missing"] else "no",
                     "why": verdict_reason(c, report["missing"], threshold),
                     "explained_pct": round(100 * (c["explained_fraction"] or 0.0), 1),
                     "delta_bic": None if c["criterion"] is None else round(c["criterion"], 1),
                     "plausible": "yes" if c["plausible"] else "no: " + "; ".join(c["problems"]),
                     "parameters": params})
    table = pd.DataFrame(rows, columns=["effect", "channels", "missing", "why", "explained_pct", "delta_bic",
                                        "plausible", "parameters"])
    return table.sort_values(["missing", "explained_pct"], ascending=[False, False], ignore_index=True)


def verdict_reason(candidate: dict, missing: Sequence[str], threshold: float) -> str:
    """Why the diagnosis concluded an effect missing or not, in words (the selection's rule,
    rackqc.pipeline.diagnose.selection: plausible and ΔBIC ≤ threshold, confirmed at the end).

    A large explained share beside "not missing" is an effect that would explain the same structure
    as one already selected, but adds too little on top of it.
    """
    bic = candidate["criterion"]
    if candidate["effect"] in missing:
        return f"missing: ΔBIC {bic:.1f} ≤ {threshold:g} and plausible"
    if not candidate["plausible"]:
        return "not missing: implausible (" + "; ".join(candidate["problems"]) + ")"
    if bic is None:
        return "not missing: not fitted (its channel is not in this run)"
    if bic > threshold:
        return (f"not missing: ΔBIC {bic:.1f} > {threshold:g} with the selected effects in the model "
                "(what it would explain, they explain already)" if missing else
                f"not missing: ΔBIC {bic:.1f} > {threshold:g}, the data do not ask for it")
    return f"not missing: dropped when the selection was confirmed (ΔBIC {bic:.1f})"


def population(reports: Sequence[dict], by: str) -> list[dict]:
    """Per group (station, day, batch), how often each effect is missing (:func:`diagnose_population`)."""
    return list(diagnose_population(reports, by=by).groups)


def warning_words(w: dict, group: dict, by: str) -> tuple[str, str]:
    """A population warning in the plant's words, (headline, the numbers behind it): an effect concluded
    in most gear sets of a group at one size (``probable_model_error``) or a gain of the baseline the
    group's runs show together (``model_gain``; rackqc.pipeline.diagnose.population)."""
    if w["kind"] == "model_gain":
        head = (f"The {GAIN_CHANNELS[w['channel']]} of {by} {group['group']} follows the prediction "
                "with gains beyond what each run's CMM allows")
        rest = (f": over {w['n_sets']} gear sets whose runs alone show nothing there, the gains average "
                f"{1 + w['gain_mean']:.3f} ± {w['gain_mean_stderr']:.3f} and scatter {w['rms_z']:.1f}× their "
                "standard errors: probably the baseline model, too small to see in one run.")
        return head, rest
    rest = (f" ({100 * w['missing_share']:.0f} % of {group['n_sets']}) with parameters that do not vary like "
            f"its physics (size spread {100 * w['size_cv']:.0f} % of its mean): probably a model error, "
            "not the pinions.")
    return f"{w['effect']} concluded in most gear sets of {by} {group['group']}", rest


def effect_order(reports: Sequence[dict]) -> list[str]:
    """Effects concluded missing anywhere in the population, most often first."""
    counts: dict[str, int] = {}
    for r in reports:
        for name in r["missing"]:
            counts[name] = counts.get(name, 0) + 1
    return sorted(counts, key=lambda n: (-counts[n], n))


def ladder(views: Sequence[GearSetView], order: Sequence[str],
           progress: Callable[[int, int], None] | None = None, test: str = TEST) -> pd.DataFrame:
    """Out-of-sample error of every gear set for the baseline and as each effect of ``order`` is added.

    One row per (step, model, gear_set, channel, error); step k has the first k effects.
    """
    steps = [list(order[:k]) for k in range(len(order) + 1)]
    rows, done = [], 0
    for view in views:
        if test not in view.runs:
            continue
        rd, baseline = run_data(view, test), model_baseline(view, ANALYTICAL, test)
        for k, effects in enumerate(steps):
            model = ANALYTICAL + "".join(f" + {e}" for e in effects)
            for channel, error in out_of_sample_error(rd, view.product, view.rack, baseline, effects).items():
                rows.append((k, model, view.info["serial"], channel, error))
        done += 1
        if progress:
            progress(done, len(views))
    return pd.DataFrame(rows, columns=["step", "model", "gear_set", "channel", "error"])


SHORT = SHORT_NAMES


# --- the night's stored diagnoses (rackqc.pipeline.diagnose.run), read instead of recomputed ---------

@dataclass(frozen=True)
class StoredReport:
    """A gear set's diagnosis as the diagnosis stage stored it, and whether it is today's.

    current: the row was made from the inputs the gear set has now (its latest rack-drive run, the
    stored prediction's inputs, the effects registered, the CMM's stated uncertainty and
    :data:`RULES_VERSION`: the stage's own input hash); ``stale`` says why not, in words.
    report: :meth:`Diagnosis.to_dict` data (None for an error row; ``error`` then says why).
    """

    report: dict | None
    model_version: str
    code_version: str
    rules_version: str
    computed_at: object
    current: bool
    stale: str = ""
    error: str | None = None

    def provenance(self) -> str:
        """Which model version and rules made it, and when, for the page."""
        return (f"model version {self.model_version} ({self.code_version}), diagnosis rules {self.rules_version}, "
                f"diagnosed {pd.Timestamp(self.computed_at):%Y-%m-%d %H:%M}")


def stored_report(store, view: GearSetView, model: str = ANALYTICAL, test: str = TEST) -> StoredReport | None:
    """The stored diagnosis of ``view`` against ``model`` (None: the night stored none)."""
    from rackqc.pipeline.diagnose.key import RULES_VERSION, why_stale
    from rackqc.read import queries

    with store.connect() as conn:
        row = queries.stored_diagnosis(conn, view.info["serial"], model)
    if row is None:
        return None
    run = view.runs.get(test)
    stale = why_stale(row, run.run_id if run is not None else None, store.settings.cmm_uncertainty(row["machine"]))
    # The hash holds RULES_VERSION: a current row was made by today's rules.
    return StoredReport(row["report"], row["model_version"], row["code_version"],
                        RULES_VERSION if not stale else "not known (made from other inputs)", row["computed_at"],
                        not stale, stale, row["error"])


def report_for(store, view: GearSetView, test: str = TEST) -> tuple[dict, StoredReport | None]:
    """The analytical diagnosis of ``view``: the stored one when it is current, else computed here
    (:func:`diagnosis_report`); with the stored row (None: nothing stored) so a page can say which."""
    stored = stored_report(store, view, ANALYTICAL, test)
    if stored is not None and stored.current and stored.report is not None:
        return stored.report, stored
    return diagnosis_report(view, test), stored


#: Diagnose page's group names -> the ``diagnoses`` column they are (queries.DIAGNOSIS_GROUPS).
GROUP_COLUMNS = {"station": "station", "batch": "batch", "day": "tested_on", "pinion lot": "pinion_lot"}


def stored_gains(row: Mapping) -> dict[str, dict]:
    """A stored diagnosis's constant gains (``diagnoses.<short>_gain``, ``_gain_stderr``) as the report's
    ``gains`` carries them, for the population's gain test; none where the row has none."""
    return {short: {"g": row[gain], "stderr": row[stderr]} for short, (gain, stderr) in DIAGNOSIS_GAIN_COLUMNS.items()
            if row.get(gain) is not None and row.get(stderr) is not None
            and not pd.isna(row[gain]) and not pd.isna(row[stderr])}


def stored_population(conn, filters, by: str | None, model: str = ANALYTICAL) -> list[dict]:
    """The population groups of :func:`diagnose_population` (shares, n, parameter spreads and the
    physics warnings) from the stored diagnoses ``filters`` select, grouped by ``by`` (a key of
    :data:`GROUP_COLUMNS`, None: one group): the same numbers as diagnosing them again, read from
    ``diagnoses``/``diagnosis_effects`` without parsing any report."""
    from rackqc.effects.registry import available_effects
    from rackqc.read import queries

    sets, found = queries.diagnosed_population(conn, filters, model)
    known = available_effects()
    amplitudes = {n: [p.name for p in known[n].parameters if p.amplitude] for n in known}
    concluded = {s: part for s, part in found.groupby("gear_set_serial")}
    column = GROUP_COLUMNS[by] if by else None
    reports = []
    for row in sets.to_dict("records"):
        mine = concluded.get(row["gear_set_serial"], found.iloc[:0])
        group = row[column] if column else "all"
        reports.append({"gear_set": row["gear_set_serial"], "missing": mine["effect"].tolist(),
                        "unexplained": list(row["unexplained"] or []),
                        "group": "(none)" if group is None else str(group),
                        "candidates": [{"effect": e, "channels": c.split("+"), "params": p, "units": u,
                                        "amplitude_params": amplitudes.get(e, [])}
                                       for e, c, p, u in zip(mine["effect"], mine["channels"], mine["params"],
                                                             mine["units"])],
                        "gains": stored_gains(row)})
    return list(diagnose_population(reports, by="group").groups)
