"""How small an effect the diagnosis can size: the standard errors behind rackqc/sample_data/hidden.py.

    python tests/diagnose/floor_report.py [--sets 12] [--seed 1] [--detection]

For every built-in effect hidden alone, plants of ``--sets`` gear sets (random
mesh phases, and for per-tooth effects also all at phase 0, the worst) are
diagnosed from their CMM reports as the proof tests do. Printed per amplitude
parameter: the fit's standard error (median, max over the runs), the smallest
amplitude the generator draws and how many of the largest σ it is, the
largest error seen as a share of the effect's amplitude (in each unit, its
largest amplitude parameter: the reference of the proof's 15 %), and the
out-of-sample RMS with the effect added over the noise floor. 15 % of an
amplitude is ≥ 4 σ from 27 σ up. ``--detection`` instead adds runouts and bows
far below those sizes to clean runs and counts how often they are found. Not a
test: docs/diagnosis.md quotes its output.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from conftest import read_cases

from rackqc.domain.channels import SHORT_NAMES
from rackqc.effects.base import EffectContext
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.pipeline.diagnose import diagnose, out_of_sample_error
from rackqc.sample_data.plant import generate_plant

PER_TOOTH = {"pinion_pitch", "pinion_helix"}


def diagnosed(effect: str, sets: int, seed: int, phase: float | None):
    with tempfile.TemporaryDirectory() as tmp:
        generate_plant(Path(tmp), sets, seed, hidden=(effect,), mesh_phase=phase)
        cases = read_cases(Path(tmp), seed)
    for case in cases:
        d = diagnose(case.run, case.product, case.rack, case.prediction())
        after = out_of_sample_error(case.run, case.product, case.rack, case.prediction(), [effect])
        ratio = max(after[SHORT_NAMES[c.channel]] / c.noise_floor for c in d.channels)
        yield case.truth["effects"][effect], next(c for c in d.candidates if c.name == effect), d, ratio


def report(effect: str, sets: int, seed: int, phase: float | None) -> None:
    stderr, smallest, worst, named, runs, oos = {}, {}, 0.0, 0, 0, []
    for true, c, d, ratio in diagnosed(effect, sets, seed, phase):
        runs += 1
        oos.append(ratio)
        named += d.missing == (effect,) and d.candidates[0].name == effect
        by_unit = {}
        for a in c.amplitudes:
            by_unit[c.units[a]] = max(by_unit.get(c.units[a], 0.0), abs(true[a]))
        for a in c.amplitudes:
            key = "per tooth" if effect in PER_TOOTH else a
            stderr.setdefault(key, []).append(c.stderr[a])
            size = by_unit[c.units[a]]              # what the 15 % refer to (conftest.amplitude_errors)
            smallest[key] = min(smallest.get(key, np.inf), size)
            worst = max(worst, abs(c.params[a] - true[a]) / by_unit[c.units[a]])
    where = "random mesh phases" if phase is None else f"mesh phase {phase}"
    print(f"{effect} ({where}): named first {named}/{runs}, "
          f"largest error {100 * worst:.1f} % of the amplitude; out-of-sample RMS with it "
          f"{np.median(oos):.2f} × the floor (median), {np.max(oos):.2f} × (largest channel, worst run)")
    for key, values in stderr.items():
        print(f"    {key}: σ median {np.median(values):.3g}, max {np.max(values):.3g}; "
              f"smallest drawn {smallest[key]:.3g} = {smallest[key] / np.max(values):.0f} σ_max")


#: Small effects added to clean runs for --detection: name -> (sizes, parameters of a size and a draw).
SMALL = {"pinion_runout": ((1.0, 2.0), lambda a, rng: {"e": a, "psi": rng.uniform(-180.0, 180.0)}),
         "rack_bow": ((5.0, 8.0), lambda a, rng: {"bow": a * rng.choice([-1.0, 1.0]), "s_bow": 0.0})}


def detection(sets: int, seed: int) -> None:
    """How often an effect far below the generator's sizes is found, added to clean runs."""
    with tempfile.TemporaryDirectory() as tmp:
        generate_plant(Path(tmp), sets, seed)
        cases = read_cases(Path(tmp), seed)
    rng = np.random.default_rng(seed)
    for name, (sizes, params_of) in SMALL.items():
        for size in sizes:
            found = 0
            for case in cases:
                effect = for_product(BUILTIN_EFFECTS[name], case.product)
                baseline = case.prediction()
                ctx = EffectContext(case.run.kinematics, case.product, case.rack, baseline.channels())
                added = effect.contribution(ctx, params_of(size, rng))["yoke_position"]
                run = dataclasses.replace(case.run, measured=dict(
                    case.run.measured, yoke_position=case.run.measured["yoke_position"] + added))
                found += name in diagnose(run, case.product, case.rack, baseline).missing
            print(f"{name} of {size:g} µm added to clean runs: found {found}/{len(cases)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=12)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--detection", action="store_true", help="only: how often small effects are found")
    args = parser.parse_args()
    if args.detection:
        return detection(args.sets, args.seed)
    for effect in sorted(BUILTIN_EFFECTS):
        report(effect, args.sets, args.seed, None)
        if effect in PER_TOOTH:
            report(effect, args.sets, args.seed, 0.0)


if __name__ == "__main__":
    main()
