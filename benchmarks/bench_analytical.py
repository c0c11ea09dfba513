"""Cost of the analytical model (seed §5) over a population, against one gear set at a time.

    python benchmarks/bench_analytical.py [--sets 2000] [--repeat 3]

``--sets`` racks of the committed demo product, each with its own random CMM
deviations (scatter of a production rack), are predicted along the nominal
rack-drive cycle (both strokes, 100 Hz: 6,000 samples) in one vectorised call,
``predict_population``. Beside it, in the same run, the same model on the
first 200 racks one call each, as a loop over gear sets would do it. Printed:
time per gear set of both, and the population call as a ratio to the loop
(< 1: vectorising pays). Best of ``--repeat``, process CPU beside wall.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

# The multibody benchmark's production rack and timer (the script's folder is on sys.path).
from bench_multibody import best_time, production_rack

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.sample_data import DEMO_PLANT

LOOP_SETS = 200


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    product = read_product(next((DEMO_PLANT / "inbox" / "products").glob("*.toml")))
    model = AnalyticalModel(product)
    kin = Kinematics.rack_drive(product)
    racks = [production_rack(product, seed) for seed in range(args.sets)]
    loop_racks = racks[:LOOP_SETS]

    population = model.predict_population(racks, kin)
    assert np.isfinite(population.yoke_position_um).any(), "the population call predicted nothing"
    pop_cpu, pop_wall = best_time(lambda: model.predict_population(racks, kin), args.repeat)
    loop_cpu, loop_wall = best_time(lambda: [model.predict_population(r, kin) for r in loop_racks], args.repeat)

    per_pop, per_loop = pop_wall / args.sets, loop_wall / len(loop_racks)
    print(f"analytical model, {args.sets} gear sets x {kin.time_s.size} samples; load average "
          f"{os.getloadavg()[0]:.1f}")
    print(f"  one vectorised call: {1e3 * per_pop:.3f} ms per gear set (CPU {1e3 * pop_cpu / args.sets:.3f} ms), "
          f"{pop_wall:.2f} s in all")
    print(f"  one call per gear set ({len(loop_racks)}): {1e3 * per_loop:.3f} ms per gear set "
          f"(CPU {1e3 * loop_cpu / len(loop_racks):.3f} ms)")
    print(f"ratio {per_pop / per_loop:.2f} of the per-gear-set loop (< 1: vectorising pays)")


if __name__ == "__main__":
    main()
