"""A tolerance run on a product of the store: what ``rackqc tolerance`` and the Tolerance page show.

One function, :func:`tolerance_report`, from the plant's data (:mod:`rackqc.design.plant`) to a
plain dict (the ``--json`` contract, docs/tolerance.md):

- ``scatter``: the fitted scatter model and the class the plant makes per ISO 1328-1 characteristic;
- ``classes``: per class (default 4..11) the predicted yield, its Monte Carlo interval, fails per check;
- ``plant``: the same for the plant's own scatter, with the share of its failures each
  characteristic drives, beside the yield the quality stage stored for its measured gear sets;
- ``loosest_class``: the loosest class reaching ``target`` (:func:`montecarlo.loosest_class`);
- ``what_if`` (when asked): one characteristic at a class, the rest as the plant makes them, and
  of last month's gear sets those a CMM limit at that class would have stopped.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from rackqc.design import montecarlo, scatter
from rackqc.design.judge import FUNCTIONAL, RESIDUAL_COLUMNS
from rackqc.design.montecarlo import Process
from rackqc.design.plant import PlantData

PLANT = "plant"
#: Stored class columns (rack_quality) of each toleranced characteristic: the rack's is the worst.
STORED_CLASSES = {"helix": ("helix_slope_l_class", "helix_slope_r_class"),
                  "profile": ("profile_slope_l_class", "profile_slope_r_class"),
                  "pitch": ("single_pitch_class", "cumulative_pitch_class")}


def parse_what_if(text: str) -> tuple[str, int]:
    """'helix=6' -> ('helix', 6); ValueError naming what is expected."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or name not in scatter.TOLERANCED or not value.strip().isdigit() or not 1 <= int(value) <= 11:
        raise ValueError(f"--what-if {text!r}: expected CHARACTERISTIC=CLASS with CHARACTERISTIC one of "
                         f"{', '.join(scatter.TOLERANCED)} and CLASS 1..11, e.g. helix=6")
    return name, int(value)


def agreement(predicted: montecarlo.Tally, stored: dict, z: float = montecarlo.Z95) -> dict:
    """Does the plant's stored yield fall where the prediction says a plant of that many gear sets lands?

    The Monte Carlo interval is the prediction's own error; the stored yield is a share of only
    ``judged`` gear sets, so it scatters about the true yield by its binomial error as well. The
    interval here holds both (95 % for the default z, normal approximation):
    p ± z √(p(1−p)/n_plant + σ²_MC).
    """
    p, n = predicted.yield_, stored["judged"]
    if not n or not math.isfinite(p):
        return {"interval": [None, None], "agrees": None}
    lo, hi = predicted.interval
    sigma_mc = (hi - lo) / (2 * montecarlo.Z95)
    half = z * math.sqrt(p * (1 - p) / n + sigma_mc ** 2)
    low, high = max(0.0, p - half), min(1.0, p + half)
    return {"interval": [low, high], "agrees": bool(low <= stored["yield"] <= high)}


def cmm_gate(last_month: pd.DataFrame, characteristic: str, flank_class: int) -> dict:
    """Last month's gear sets a CMM limit at ``flank_class`` on ``characteristic`` would have stopped:
    those whose rack's stored class of it (the worse flank; fp and Fp for pitch) is worse, split by what
    their bench said. A rack with an unknown class is not counted as stopped."""
    classes = last_month[list(STORED_CLASSES[characteristic])].apply(pd.to_numeric, errors="coerce").max(axis=1)
    stopped = classes > flank_class
    status = last_month[list(FUNCTIONAL)]
    failed = (status == "fail").any(axis=1)
    passed = (status == "pass").all(axis=1)
    days = sorted(last_month["tested_on"]) if len(last_month) else []
    return {"gear_sets": len(last_month), "from": str(days[0]) if days else None,
            "to": str(days[-1]) if days else None, "stopped_at_cmm": int(stopped.sum()),
            "failed_at_bench": int(failed.sum()),
            "scrapped_at_cmm_instead_of_bench": int((stopped & failed).sum()),
            "stopped_but_passed_bench": int((stopped & passed).sum()),
            "still_failed_at_bench": int((~stopped & failed).sum())}


def residual_summary(residual) -> dict:
    """How many gear sets the bench residual comes from, and its mean and σ per checked quantity."""
    if residual is None:
        return {"gear_sets": 0}
    names = [c if p is None else f"{c}_{('min', 'max')[p]}" for c, p in RESIDUAL_COLUMNS]
    return {"gear_sets": len(residual),
            **{n: {"mean": float(residual[:, j].mean()), "sd": float(residual[:, j].std(ddof=1))}
               for j, n in enumerate(names)}}


def tolerance_report(plant: PlantData, samples: int = 20_000, seed: int = 1, target: float = 0.99,
                     classes: Sequence[int] = montecarlo.DEFAULT_CLASSES, what_if: tuple[str, int] | None = None,
                     on_block: Callable[[int], None] | None = None, on_plan: Callable[[int], None] | None = None,
                     residual: bool = True, empirical: bool = True, shares: bool = True,
                     multibody: int = 0) -> dict:
    """The tolerance run (module docstring). ``samples`` racks per process; ``residual=False`` judges
    the model's channels alone (no bench residual); ``empirical=False`` draws the racks' levels and
    trends from a Gaussian; ``shares=False`` leaves out the failure shares (they cost up to twelve more
    model passes over the plant's failing racks); ``multibody``: racks of the plant's scatter judged with
    the multibody model too (``multibody_sample``). Raises ValueError when the racks cannot be fitted."""
    product = plant.product
    known = np.isfinite(plant.residual).all(axis=1)
    # With a bench residual, the racks fitted are those whose gear set gives one (they are paired).
    use_residual = residual and known.sum() >= scatter.MIN_RACKS
    model = scatter.fit_scatter(product, plant.racks, empirical, keep=known if use_residual else None)
    quantiles = scatter.pilot_quantiles_um(product, model)
    processes = [Process(f"class {a}", scatter.class_scales(product, quantiles, a), a) for a in classes]
    processes.append(Process(PLANT, {}))
    if what_if:
        name, a = what_if
        s = scatter.characteristic_scale(product, quantiles, name, a)
        kinds = scatter.TOLERANCED[name][0]
        processes.append(Process(f"plant, {name} at class {a}", {k: s for k in kinds}, a))
    bench = plant.residual[model.rows] if use_residual else None
    if on_plan:
        on_plan(samples)
    tallies = montecarlo.simulate(product, model, processes, samples, seed, bench,
                                  shares_of=PLANT if shares else None, on_block=on_block)
    class_tallies = [tallies[p.label] for p in processes if p.label.startswith("class ")]
    stored = plant.stored_yield()
    report = {
        "product": product.id, "samples": samples, "seed": seed, "target": target,
        "bench_residual": residual_summary(bench),
        "scatter": model.as_dict() | {"classes": scatter.plant_classes(product, quantiles),
                                      "quantiles_um": quantiles, "coverage": scatter.PROCESS_COVERAGE},
        "classes": [t.as_dict() for t in class_tallies],
        "loosest_class": montecarlo.loosest_class(class_tallies, target),
        "plant": tallies[PLANT].as_dict() | {"stored": stored, "check": agreement(tallies[PLANT], stored)},
        "groups": scatter.groups(),
    }
    if multibody:
        report["multibody"] = montecarlo.multibody_sample(product, model, Process(PLANT, {}), multibody, seed, bench)
    if what_if:
        name, a = what_if
        report["what_if"] = tallies[processes[-1].label].as_dict() | {
            "characteristic": name, "words": scatter.TOLERANCED[name][2], "scale": float(processes[-1].scales[
                scatter.TOLERANCED[name][0][0]]), "last_month": cmm_gate(plant.last_month(), name, a)}
    return report


def share_rows(report: dict) -> list[dict]:
    """The plant's failure shares as rows (group, plant words, share), largest first."""
    shares = report["plant"].get("failure_shares") or {}
    rows = [{"group": g, "words": report["groups"][g], "share": float(v)} for g, v in shares.items()]
    return sorted(rows, key=lambda r: -r["share"])
