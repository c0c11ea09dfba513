"""Speed of diagnosing one gear set against every built-in effect, against the issues' limits.

    python benchmarks/bench_diagnose.py [--sets 6] [--repeat 5] [--baseline both|analytical|multibody]
                                        [--hidden pinion_runout,yoke_friction,rack_bow]

A small plant is generated with a few effects hidden (so that selection takes
several steps and the nonlinear runout is fitted), its rack-drive runs are
read back with the real readers and the baselines are predicted (the
analytical model, and the multibody one, whose residual holds the model-form
structure the analytical one does not); then ``diagnose`` (residuals, noise
floor, candidate terms, forward selection, consistency checks, refined floor,
unexplained structure) is timed per gear set and baseline: the best of
``--repeat`` calls, wall clock and process CPU. Printed as ratios (< 1 passes)
to issue 13's 0.3 s a gear set and to the night's share (issue 15 part 4:
0.12 s CPU against the analytical baseline, 0.2 s against the multibody one,
what leaves a 2,000-gear-set night inside 10 minutes on 2 cores).

BLAS runs single-threaded, as in a dask worker (distributed sets
``OMP/MKL/OPENBLAS_NUM_THREADS=1`` for every worker it spawns) and as the
compute stage should run diagnosis anyway, gear sets in parallel: the
matrices are small, and a threaded BLAS on them mostly waits for its threads
(about 2-3x slower on a busy 2-core machine). ``--blas-threads`` overrides it.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":       # before numpy is imported, so that OpenBLAS reads it
    _threads = sys.argv[sys.argv.index("--blas-threads") + 1] if "--blas-threads" in sys.argv else "1"
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, _threads)

import argparse
import json
import statistics
import tempfile
import time
from datetime import datetime
from pathlib import Path

from rackqc.domain.product import read_product
from rackqc.effects.builtin import BUILTIN_EFFECTS
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.diagnose import diagnose, from_bench_run
from rackqc.pipeline.diagnose.coloured import clear_variogram_cache
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms
from rackqc.pipeline.ingest.calypso import read_calypso
from rackqc.pipeline.ingest.dfq import read_dfq
from rackqc.sample_data.plant import generate_plant

LIMIT_S = 0.3                                             # issue 13: one gear set's diagnosis
NIGHT_SHARE_S = {"analytical": 0.12, "multibody": 0.2}    # issue 15 part 4: CPU a gear set and baseline


def gear_sets(out: Path, baselines=("analytical",)):
    """(run data, product, rack, {baseline name: prediction}) of every gear set's first rack-drive run."""
    truth = json.loads((out / "truth.json").read_text(encoding="utf-8"))
    inbox = out / truth["inbox"]
    product = read_product(next((inbox / "products").glob("*.toml")))
    models = {"analytical": AnalyticalModel(product)}
    if "multibody" in baselines:
        from rackqc.physics.multibody import MultibodyModel

        models["multibody"] = MultibodyModel(product)
    for gs in truth["gear_sets"].values():
        run = next(r for r in gs["runs"] if r["test"] == "rack_drive" and r["attempt"] == 1)
        path = inbox / run["file"]
        bench = read_bench_tdms(path) if path.suffix == ".tdms" else read_bench_csv(path)
        cmm = inbox / run["cmm_file"]
        values = (read_dfq(cmm) if cmm.suffix == ".dfq" else read_calypso(cmm)).values
        mine = values[values["rack_serial"] == gs["rack_serial"]]
        measured = mine.loc[mine["measured_at"] < datetime.fromisoformat(run["start_time"]), "measured_at"].max()
        rack = RackGeometry.from_cmm(mine[mine["measured_at"] == measured], product)
        data = from_bench_run(bench)
        yield data, product, rack, {name: models[name].predict(rack, data.kinematics) for name in baselines}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=6)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--hidden", default="pinion_runout,yoke_friction,rack_bow")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--blas-threads", default="1", help="BLAS threads (default 1, as in a dask worker)")
    parser.add_argument("--baseline", default="both", choices=["both", "analytical", "multibody"],
                        help="the baseline prediction(s) diagnosed against (default both)")
    args = parser.parse_args()
    hidden = tuple(h for h in args.hidden.split(",") if h)
    effects = sorted(BUILTIN_EFFECTS)
    baselines = ("analytical", "multibody") if args.baseline == "both" else (args.baseline,)

    with tempfile.TemporaryDirectory() as tmp:
        generate_plant(tmp, args.sets, args.seed, hidden=hidden)
        cases = list(gear_sets(Path(tmp), baselines))
    print(f"diagnose one gear set against {len(effects)} built-in effects, hidden {hidden or 'none'}, "
          f"{len(cases)} gear sets, best of {args.repeat}, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, "
          f"load average {os.getloadavg()[0]:.1f}")
    for name in baselines:
        data, product, rack, predicted = cases[0]
        diagnose(data, product, rack, predicted[name], effects=effects, model=name)    # imports and caches warm
        walls, cpus, found = [], [], []
        for data, product, rack, predicted in cases:
            best_wall = best_cpu = float("inf")
            for _ in range(args.repeat):
                # Each night's run is new to the worker: its coloured-noise variograms are computed
                # once per run (kept only for the run's other channels), so each repeat starts cold.
                clear_variogram_cache()
                w0, c0 = time.perf_counter(), time.process_time()
                report = diagnose(data, product, rack, predicted[name], effects=effects, model=name)
                best_wall = min(best_wall, time.perf_counter() - w0)
                best_cpu = min(best_cpu, time.process_time() - c0)
            walls.append(best_wall)
            cpus.append(best_cpu)
            found.append(report.missing)
        share = NIGHT_SHARE_S[name]
        print(f"  {name} baseline: missing found {sorted({m for f in found for m in f})} "
              f"({sum(set(f) == set(hidden) for f in found)}/{len(found)} sets exactly the hidden ones)")
        for label, values in (("wall", walls), ("cpu ", cpus)):
            median, worst = statistics.median(values), max(values)
            print(f"    {label}: median {median * 1e3:6.1f} ms  max {worst * 1e3:6.1f} ms   "
                  f"ratio to {LIMIT_S:.1f} s: median {median / LIMIT_S:.2f}  max {worst / LIMIT_S:.2f};  "
                  f"to the night's {share:.2f} s: median {median / share:.2f}  max {worst / share:.2f}")


if __name__ == "__main__":
    main()
