"""Cost of the tolerance Monte Carlo (issue 19, part 6): 100,000 racks drawn, predicted and judged.

    python benchmarks/bench_tolerance.py [--racks 100000] [--repeat 1]

The scatter model is fitted to 600 racks of the sample plant's generator (four
heat-treatment batches of the committed demo product); ``--racks`` racks of
the plant's scatter are then drawn, predicted with the analytical model on the
quality stage's two nominal cycles (rack drive and pinion drive at 20 Hz:
1,200 + 736 samples a rack), given a bench residual and judged with the four
functional checks, on the Monte Carlo's two threads. Beside it, in the same
run, the same racks through ``predict_population`` alone, one call per cycle
and block of 2,000 racks (one call of 100,000 racks would hold 6 GB of
channels; the model works in blocks of 64 gear sets either way), on one
thread. Printed: both wall times, their ratio, and whether the Monte Carlo
stays within the issue's limit of 30 s. Best of ``--repeat``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from rackqc.design import judge, montecarlo, scatter
from rackqc.domain.product import read_product
from rackqc.physics.analytical import predict_population, stack_racks
from rackqc.sample_data import DEMO_PLANT
from rackqc.sample_data.racks import draw_batch, make_rack

LIMIT_S = 30.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--racks", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()

    product = read_product(next((DEMO_PLANT / "inbox" / "products").glob("*.toml")))
    rng = np.random.default_rng(0)
    fitted = []
    for b in range(4):
        batch = draw_batch(f"B{b}", b, rng)
        fitted += [make_rack(product, f"R{b}-{i}", batch, rng).geometry for i in range(150)]
    model = scatter.fit_scatter(product, fitted)
    residual = np.zeros((model.n_racks, len(judge.RESIDUAL_COLUMNS)))
    cycles = judge.nominal_cycles(product)

    def monte_carlo(n=args.racks):
        return montecarlo.simulate(product, model, [montecarlo.Process("plant", {})], n, seed=1,
                                   residual=residual)["plant"]

    blocks = [scatter.draw_racks(product, model, scatter.Latent.draw(model, n, rng))
              for n in (min(montecarlo.BLOCK, args.racks - s) for s in range(0, args.racks, montecarlo.BLOCK))]

    def model_alone():
        for racks in blocks:
            for kin in cycles.values():
                predict_population(product, stack_racks(racks), kin)

    monte_carlo(montecarlo.BLOCK)                 # warm-up: imports and caches, one block
    (mc_cpu, mc_wall), tally = _best(monte_carlo, args.repeat)
    assert tally.racks == args.racks and tally.judged == args.racks, "the Monte Carlo judged no rack"
    (ref_cpu, ref_wall), _ = _best(model_alone, args.repeat)
    samples = sum(k.time_s.size for k in cycles.values())
    print(f"tolerance Monte Carlo, {args.racks} racks x {samples} samples (two nominal cycles); "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    print(f"  Monte Carlo (draw, predict, residual, judge; {montecarlo.THREADS} threads): {mc_wall:.1f} s wall, "
          f"CPU {mc_cpu:.1f} s; yield {tally.yield_:.4f}")
    print(f"  predict_population alone, same racks, one thread: {ref_wall:.1f} s wall, CPU {ref_cpu:.1f} s")
    print(f"ratio {mc_wall / ref_wall:.2f} of the model alone; limit {LIMIT_S:.0f} s: "
          f"{'within' if mc_wall <= LIMIT_S else 'OVER'}")


def _best(call, repeat: int):
    """(best CPU time, best wall time) of ``repeat`` calls, s, and the last call's result; CPU time is
    this process's (all its threads), wall time shows what sharing the machine did."""
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        result = call()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return (min(cpu), min(wall)), result


if __name__ == "__main__":
    main()
