"""The rates of issue 13's harder proof, graded against the generator's truth: docs/diagnosis.md's table.

    python tests/diagnose/rates.py [--sets 12] [--seed 1] [--workers 2]
    python tests/diagnose/rates.py --power [--sets 20] [--seed 1]     # detection rate vs size in σ
                                                   # (two built-ins and the constant gain)
    python tests/diagnose/rates.py --plugins [--sets 20] [--seed 1]   # outside effects as plug-ins

Every scenario is a fresh plant (seed from --seed and the scenario), its rack-drive runs read back
with the real readers and diagnosed against the analytical model on the CMM report each run uses.
Columns: gear sets; a catalogue effect concluded where none is hidden (or a wrong one); the
scenario's own finding (model form on either channel; the outside effect under ``unexplained`` on
its channel; the hidden built-in named exactly with every amplitude within 10 %); a model-form
finding where the bench has no model error and no outside effect (clean, coloured noise, catalogue
effects: a false alarm of its own kind); any structure left under ``unexplained`` where nothing
outside the catalogue is hidden (clean and catalogue rows: the structure screen's false alarms); and
the yoke and roll floors within ±20 % of the truth's
(station σ and the CMM's U/2 propagated); and the gear sets of a station whose population (the
scenario's gear sets grouped by bench station) warns of a gain on a channel. The gain rows ``gain ±30 % on the true rack`` move each run's
yoke travel and roll by ±30 % of the prediction from the true rack (:func:`with_gain`) and count the
constant gain's own finding.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import zlib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from rackqc.pipeline.diagnose import diagnose
from rackqc.sample_data.hidden import OUTSIDE_CHANNEL
from rackqc.sample_data.plant import generate_plant


def _proof():
    """tests/diagnose/conftest.py (read_cases, _amplitude_errors), loaded under a name of its own when
    first needed: as the module ``conftest`` it would hide tests/conftest.py, which diagnoseplant and
    pytest expect under that name (test_rates.py imports this file inside a pytest session)."""
    if "rackqc_diagnose_proof" not in sys.modules:
        import importlib.util

        sys.path[:0] = [p for p in (str(Path(__file__).parent.parent),) if p not in sys.path]   # diagnoseplant
        spec = importlib.util.spec_from_file_location("rackqc_diagnose_proof", Path(__file__).parent / "conftest.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["rackqc_diagnose_proof"] = module
        spec.loader.exec_module(module)
    return sys.modules["rackqc_diagnose_proof"]




SCENARIOS = (
    [("clean", {})]
    + [(f"model error: {e}", {"model_errors": (e,)}) for e in ("engagement_shape", "gain", "position_shift")]
    + [(f"model error: gain {g:+.0%} on the true rack", {"gain": g}) for g in (0.3, -0.3)]
    + [(f"AR(1) yoke noise φ {phi}, σ {s} µm", {"coloured_noise": {"yoke_position": (phi, s)}})
       for phi, s in ((0.9, 0.2), (0.99, 0.2), (0.999, 0.4))]
    + [(f"AR(1) roll noise φ {phi}, σ {s}°", {"coloured_noise": {"rack_roll": (phi, s)}})
       for phi, s in ((0.99, 0.0006), (0.999, 0.0006))]
    + [(f"outside: {e}", {"hidden": (e,)}) for e in OUTSIDE_CHANNEL]
    + [(f"catalogue: {e}", {"hidden": (e,)}) for e in ("pinion_runout", "pinion_pitch", "pinion_helix",
                                                        "rack_bow", "thermal_drift", "yoke_friction")]
)


def with_gain(case, gain: float):
    """The case's run with yoke travel and roll following (1 + ``gain``) × the prediction from the TRUE
    rack (what a CMM without error would report), its sensor noise kept: a generator that does not
    share the diagnosis's assumptions, whose baseline is computed from the CMM-measured rack."""
    from dataclasses import replace

    true = case.prediction(exact=True).channels()
    measured = dict(case.run.measured)
    for ch in ("yoke_position", "rack_roll"):
        measured[ch] = measured[ch] + gain * true[ch]
    return replace(case, run=replace(case.run, measured=measured))


def grade(name: str, plant: dict, case, d) -> dict:
    hidden = plant.get("hidden", ())
    catalogue = [h for h in hidden if h not in OUTSIDE_CHANNEL]
    out = {"false": set(d.missing) - set(catalogue) != set() or (not catalogue and bool(d.missing))}
    if "gain" not in plant and "model_errors" not in plant and len(catalogue) == len(hidden):
        out["model_form_false"] = any(u.domain == "model_form" for u in d.unexplained)
        if "coloured_noise" not in plant:    # nothing outside the catalogue: any structure left is false
            out["structure_false"] = bool(d.unexplained)
    if "gain" in plant:     # the constant gain itself, on either channel
        out["found"] = any(u.domain == "model_form" and u.detail.get("term") == "gain" for u in d.unexplained)
    elif "model_errors" in plant:
        out["found"] = any(u.domain == "model_form" for u in d.unexplained)
    elif hidden and not catalogue:
        out["found"] = any(u.channel == OUTSIDE_CHANNEL[hidden[0]] for u in d.unexplained)
    elif catalogue:
        exact = list(d.missing) == catalogue
        cand = next((c for c in d.candidates if c.name == catalogue[0] and c.selected), None)
        true = case.truth["effects"].get(catalogue[0], {})
        out["found"] = exact and cand is not None and all(err <= allowed for _, err, allowed in
                                                          _proof()._amplitude_errors(cand, true, 0.10))
    floors = []
    for c in d.channels:
        if c.channel in ("yoke_position", "rack_roll"):
            true = np.sqrt(case.truth["noise"][c.channel] ** 2 + c.space_noise_cmm ** 2 * (2 / 3))
            floors.append(abs(c.noise_floor / true - 1) <= 0.2)
    out["floor"] = all(floors)
    return out


def scenario_row(name: str, plant: dict, sets: int, seed0: int) -> str:
    """One table row: a fresh plant of ``sets`` gear sets for the scenario, diagnosed and graded."""
    seed = zlib.crc32(f"{seed0}:{name}".encode())
    generator = {k: v for k, v in plant.items() if k != "gain"}
    with tempfile.TemporaryDirectory() as tmp:
        generate_plant(tmp, sets, seed, **generator)
        cases = _proof().read_cases(Path(tmp), seed)
        if "gain" in plant:
            cases = [with_gain(c, plant["gain"]) for c in cases]
        reports = [diagnose(c.run, c.product, c.rack, c.prediction()) for c in cases]
        grades = [grade(name, plant, c, d) for c, d in zip(cases, reports)]
    n = len(grades)
    gains = population_gain_sets(reports)
    found = [g["found"] for g in grades if "found" in g]
    model_form = [g["model_form_false"] for g in grades if "model_form_false" in g]
    structure = [g["structure_false"] for g in grades if "structure_false" in g]
    return (f"| {name} | {n} | {sum(g['false'] for g in grades)} | "
            f"{f'{sum(found)} of {len(found)}' if found else '–'} | "
            f"{f'{sum(model_form)} of {len(model_form)}' if model_form else '–'} | "
            f"{f'{sum(structure)} of {len(structure)}' if structure else '–'} | {sum(g['floor'] for g in grades)} of {n} | "
            f"{gains} of {n} |")


def population_gain_sets(reports) -> int:
    """Gear sets of a station whose population warns of a gain (population.gain_warnings)."""
    from rackqc.pipeline.diagnose import diagnose_population

    groups = diagnose_population(reports, by="station").groups
    return sum(g["n_sets"] for g in groups if any(w["kind"] == "model_gain" for w in g["warnings"]))


#: The outside effects written as plug-ins, as an engineer would from the report (tests/data/plugins).
PLUGINS = Path(__file__).parents[1] / "data" / "plugins"


def plugin_row(effect: str, sets: int, seed0: int) -> str:
    """The outside effect written as a plug-in file (``PLUGINS``; the dent's at the space the report
    said stands out, as the engineer would type it in): how often it is named, and the out-of-sample
    RMS of its channel with it fitted (validation.out_of_sample_error) against 1.2 × the floor, the
    report's and the truth's (station σ and the CMM's U/2 propagated, as :func:`grade`), and against
    1.2 × what the true effect leaves (:func:`achievable`)."""
    from rackqc.pipeline.diagnose import out_of_sample_error

    seed = zlib.crc32(f"{seed0}:plugin:{effect}".encode())
    short = {"yoke_position": "yoke", "rack_roll": "roll"}[OUTSIDE_CHANNEL[effect]]
    named, within, within_truth, within_reach, ratios = 0, 0, 0, 0, []
    with tempfile.TemporaryDirectory() as tmp:
        generate_plant(Path(tmp) / "plant", sets, seed, hidden=(effect,))
        cases = _proof().read_cases(Path(tmp) / "plant", seed)
        for i, c in enumerate(cases):
            plugin = PLUGINS / f"{effect}.py"
            if effect == "space_dent":
                first = diagnose(c.run, c.product, c.rack, c.prediction())
                # The space the report says stands out most: the CMM-floor finding's first (they are
                # ordered by how far each exceeds), else the tooth-space domain's.
                spaces = [k for domain in ("space_scatter", "tooth_space") for u in first.unexplained
                          if u.domain == domain for k in u.detail.get("spaces", [])]
                if not spaces:
                    ratios.append(np.nan)
                    continue
                plugin = Path(tmp) / f"space_dent_{i}.py"
                plugin.write_text((PLUGINS / "space_dent.py").read_text(encoding="utf-8")
                                  .replace("SPACE = 7", f"SPACE = {int(spaces[0])}"), encoding="utf-8")
            d = diagnose(c.run, c.product, c.rack, c.prediction(), plugins=[plugin])
            named += list(d.missing) == [effect]
            channel = next(x for x in d.channels if x.channel == OUTSIDE_CHANNEL[effect])
            oos = out_of_sample_error(c.run, c.product, c.rack, c.prediction(), [effect], plugins=[plugin])[short]
            true = np.sqrt(c.truth["noise"][channel.channel] ** 2 + channel.space_noise_cmm ** 2 * (2 / 3))
            within += oos <= 1.2 * channel.noise_floor
            within_truth += oos <= 1.2 * true
            reach = achievable(c, effect)[short]
            within_reach += oos <= 1.2 * reach
            ratios.append(oos / reach)
    n = len(cases)
    return (f"| {effect} ({short}) | {n} | {named} of {n} | {within} of {n} | {within_truth} of {n} | "
            f"{within_reach} of {n} | {np.nanmedian(ratios):.2f} ({np.nanmax(ratios):.2f}) |")


def achievable(case, effect: str) -> dict[str, float]:
    """The out-of-sample RMS per channel of the run with the outside effect's true contribution taken
    off (the generator's class at the truth's parameters, on the diagnosis's own baseline): what a
    plug-in of that form reaches at best. Above the floor for the gains: the bench multiplies the
    true rack's prediction, so the CMM's error of the baseline is scaled by the gain too."""
    from dataclasses import replace

    from rackqc.effects.base import EffectContext
    from rackqc.pipeline.diagnose import out_of_sample_error
    from rackqc.sample_data.hidden import OUTSIDE_EFFECTS

    prediction = case.prediction()
    ctx = EffectContext(case.run.kinematics, case.product, case.rack, prediction.channels())
    true = OUTSIDE_EFFECTS[effect]().contribution(ctx, case.truth["effects"][effect])
    measured = dict(case.run.measured)
    for ch, v in true.items():
        measured[ch] = measured[ch] - v
    return out_of_sample_error(replace(case.run, measured=measured), case.product, case.rack, prediction, [])


#: Effect sizes of the power curve, in standard errors of the fit (σ of its amplitude).
POWER_SIGMAS = (2, 3, 5, 8, 12)
#: effect -> (its amplitude parameter, a size that is surely found: where σ is read off).
POWER_EFFECTS = {"pinion_runout": ("e", 5.0), "rack_bow": ("bow", 30.0)}


def power_rows(effect: str, sets: int, seed0: int) -> list[str]:
    """Detection rate of ``effect`` added to clean gear sets at POWER_SIGMAS × σ of its fit.

    σ per gear set: the stderr of the amplitude when the effect is added at a surely-found size (the
    fit's own, honest: docs/diagnosis.md "Fitting an effect"); then the same gear set with the effect
    at k·σ, "found" = named missing (with nothing else wrongly concluded)."""
    from dataclasses import replace

    from rackqc.effects.base import EffectContext
    from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product

    amplitude, sure = POWER_EFFECTS[effect]
    seed = zlib.crc32(f"{seed0}:power:{effect}".encode())
    found = {k: 0 for k in POWER_SIGMAS}
    sigmas, n = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        generate_plant(tmp, sets, seed)
        for c in _proof().read_cases(Path(tmp), seed):
            term = for_product(BUILTIN_EFFECTS[effect], c.product)
            prediction = c.prediction()
            ctx = EffectContext(c.run.kinematics, c.product, c.rack, prediction.channels())
            params = {p.name: 0.0 for p in term.parameters} | {amplitude: 1.0}
            unit = term.contribution(ctx, params)

            def run_with(size):
                measured = dict(c.run.measured)
                for ch, v in unit.items():
                    measured[ch] = measured[ch] + size * v
                return diagnose(replace(c.run, measured=measured), c.product, c.rack, prediction)

            sure_fit = next((x for x in run_with(sure).candidates if x.name == effect), None)
            sigma = sure_fit.stderr.get(amplitude) if sure_fit is not None else None
            if not sigma or not np.isfinite(sigma):
                continue
            n += 1
            sigmas.append(sigma)
            for k in POWER_SIGMAS:
                found[k] += run_with(k * sigma).missing == (effect,)
    unit = next(p.unit for p in BUILTIN_EFFECTS[effect].parameters if p.name == amplitude)
    return [f"| {effect} ({amplitude}, σ median {np.median(sigmas):.2g} {unit}) | {n} | "
            + " | ".join(f"{found[k]} of {n}" for k in POWER_SIGMAS) + " |"]


def gain_power_rows(sets: int, seed0: int) -> list[str]:
    """Detection rate of a constant gain on the prediction (:func:`with_gain`, both channels) at
    POWER_SIGMAS × σ of the roll's gain, that σ read off the gain term fitted alone on each clean gear
    set (dilution corrected, as the diagnosis fits it); "found": a constant-gain model-form finding
    on either channel and no catalogue effect concluded."""
    from rackqc.pipeline.diagnose.diagnosis import prepare
    from rackqc.pipeline.diagnose.fit import fit_model
    from rackqc.pipeline.diagnose.model_form import rack_gain_dilution

    seed = zlib.crc32(f"{seed0}:power:gain".encode())
    found = {k: 0 for k in POWER_SIGMAS}
    sigmas = []
    with tempfile.TemporaryDirectory() as tmp:
        generate_plant(tmp, sets, seed)
        for c in _proof().read_cases(Path(tmp), seed):
            dilution = rack_gain_dilution(c.product, c.rack)
            problem = prepare(c.run, c.product, c.rack, c.prediction(), [], model_form=True, dilution=dilution)
            sigma = fit_model(problem, ["model_form:gain:roll"]).fits["model_form:gain:roll"].stderr["g"]
            if not np.isfinite(sigma):
                continue
            sigmas.append(sigma)
            for k in POWER_SIGMAS:
                d = diagnose(with_gain(c, k * sigma).run, c.product, c.rack, c.prediction())
                found[k] += d.missing == () and any(u.domain == "model_form" and u.detail.get("term") == "gain"
                                                    for u in d.unexplained)
    n = len(sigmas)
    return [f"| constant gain, both channels (g, σ of the roll's median {np.median(sigmas):.2g}) | {n} | "
            + " | ".join(f"{found[k]} of {n}" for k in POWER_SIGMAS) + " |"]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", default="", help="scenarios whose name contains this")
    ap.add_argument("--workers", type=int, default=2, help="processes, one scenario each (default 2)")
    ap.add_argument("--power", action="store_true",
                    help="the power curve instead: detection rate against effect size in σ of the fit")
    ap.add_argument("--plugins", action="store_true",
                    help="each outside effect written as a plug-in: named, and its out-of-sample error")
    args = ap.parse_args(argv)
    if args.plugins:
        print("| outside effect as a plug-in | gear sets | named exactly | out-of-sample ≤ 1.2 × floor | "
              "≤ 1.2 × the truth's floor | ≤ 1.2 × what the true effect leaves | out-of-sample / what the "
              "true effect leaves: median (max) |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        with ProcessPoolExecutor(max(1, args.workers)) as pool:
            for row in [pool.submit(plugin_row, e, args.sets, args.seed) for e in OUTSIDE_CHANNEL]:
                print(row.result(), flush=True)
        return
    if args.power:
        print("| effect | gear sets | " + " | ".join(f"{k} σ" for k in POWER_SIGMAS) + " |")
        print("| --- | --- |" + " --- |" * len(POWER_SIGMAS))
        with ProcessPoolExecutor(max(1, args.workers)) as pool:
            jobs = [pool.submit(power_rows, e, args.sets, args.seed) for e in POWER_EFFECTS]
            jobs.append(pool.submit(gain_power_rows, args.sets, args.seed))
            for rows in jobs:
                print("\n".join(rows.result()), flush=True)
        return
    print("| scenario | gear sets | catalogue effect wrongly concluded | its finding | model form where none "
          "| structure left where none | floors within ±20 % | station warns of a gain |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    chosen = [(name, plant) for name, plant in SCENARIOS if args.only in name]
    with ProcessPoolExecutor(max(1, args.workers)) as pool:
        rows = [pool.submit(scenario_row, name, plant, args.sets, args.seed) for name, plant in chosen]
        for row in rows:
            print(row.result(), flush=True)


if __name__ == "__main__":
    main()
