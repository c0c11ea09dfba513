"""Cost of the multibody model (docs/performance.md, "Multibody model").

    python benchmarks/bench_multibody.py [--repeat N]

One rack-drive run of RP7-M20 (both strokes, ±75 mm, 0.1 mm steps: 3000
samples) on one core, against the 0.1 s target of issue 15 and against the solver
as it was before it (numpy, blocks of 256 positions, each from the analytical start),
measured in the same run, lever by lever (the last: Newton and its line search compiled,
against the Python Newton on the compiled balances it replaced), and what a new process pays for its first
run (numba's compile, or its cache); in the default reading of K (per
node of chord facets) and in the one-node-per-flank reading; then how the cost
grows with the Gauss nodes per loaded interval and with the number of rack
positions, and what the
alternative of one warm-started Newton per position would cost. The rack
carries the CMM scatter of a production rack (helix σ 0.008°, pressure angle
σ 0.033°, single pitch σ 2.6 µm, over-ball σ 2.7 µm), so Newton meets real
contact-set changes.
"""

from __future__ import annotations

import os

# One core: single-threaded BLAS (set before numpy loads) and, where the OS
# allows it, the process pinned to one CPU.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody import MultibodyModel
from rackqc.physics.multibody.contact import CHORD_FACET_MM
from rackqc.physics.multibody.equilibrium import FREE, balance, contact_set, contact_state
from rackqc.physics.multibody.model import _STEP_CAP, start_poses
from rackqc.physics.multibody.rack_flanks import rack_flank_planes
from rackqc.physics.multibody.solver import newton
from rackqc.sample_data.racks import scattered_rack

PRODUCT_FILE = Path(__file__).parents[1] / "tests" / "data" / "products" / "RP7-M20.toml"
TARGET_S = 0.1
#: The solver before issue 15, and each lever alone (MultibodyModel's solver options).
SOLVERS = {"before (numpy, 6 blocks of 256 positions, analytical start)":
           dict(warm_strides=(1,), chunk_positions=256, kernel="numpy"),
           "numpy, one batch, analytical start": dict(warm_strides=(1,), kernel="numpy"),
           "numpy, one batch, warm-started passes": dict(kernel="numpy"),
           "numba balances, one batch, analytical start": dict(warm_strides=(1,), kernel="balances"),
           "numba balances, Python Newton, warm-started passes (before issue 15 part 4)": dict(kernel="balances"),
           "numba Newton and balances, warm-started passes (default)": dict()}
#: The row the default is compared with besides the first: the solver it replaced, measured in the same run.
PREVIOUS = "numba balances, Python Newton, warm-started passes (before issue 15 part 4)"
#: A new process's first run: imports, the kernel compiled or loaded from numba's cache, one run.
COLD_PROCESS = """
import time
from bench_multibody import PRODUCT_FILE, production_rack
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.multibody import MultibodyModel
product = read_product(PRODUCT_FILE)
MultibodyModel(product).predict(production_rack(product),
                                Kinematics.rack_drive(product, stroke_mm=75.0, speed_mm_s=10.0, rate_hz=100.0))
print(time.process_time())
"""


def production_rack(product, seed: int = 7) -> RackGeometry:
    """The benchmark's rack: production CMM scatter (rackqc.sample_data.racks.SPACE_SCATTER), seed 7."""
    return scattered_rack(product, np.random.default_rng(seed))


def best_time(call, repeat: int) -> tuple[float, float]:
    """Best CPU time and best wall time of ``repeat`` calls, s.

    CPU time of this (single-threaded, pinned) process is the cost on one core
    even when other work shares the machine; wall time shows what that sharing did.
    """
    call()                                                  # first call: imports, caches
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        call()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def per_position_newton(model: MultibodyModel, rack: RackGeometry, s: np.ndarray) -> None:
    """The alternative design: one Newton per position, warm-started from the last."""
    flanks, planes = model.flanks(), rack_flank_planes(model.product, rack)
    reference, free = planes.position_mm.size // 2, FREE["rack_drive"]
    start = start_poses(model, planes, flanks, rack, s, reference, "rack_drive")
    yoke = model.product.yoke
    scale = np.array([yoke.preload_N, yoke.preload_N * 7.79, yoke.preload_N * 7.79])
    previous = None
    for k in range(s.size):
        pose = start[k:k + 1].copy()
        if previous is not None:
            pose[0, :2] = previous[:2]
            pose[0, 2] += previous[2] - start[k - 1, 2]      # keep the last transmission error
        contacts = contact_set(planes, flanks, pose, reference, model.flank_stiffness_N_per_mm)

        def evaluate(q, rows, pose=pose, contacts=contacts):
            full = pose.copy()
            full[:, free] = q
            state = contact_state(contacts, flanks, full, model.exponent, model.nodes)
            return (*balance(contacts, state, full, free, yoke.preload_N, yoke.spring_rate_N_per_mm),
                    model._potential(state, full))

        solved = newton(evaluate, pose[:, free], scale, _STEP_CAP[list(free)], model.tolerance)
        previous = solved.solution[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed repeats per case (best is reported)")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    product = read_product(PRODUCT_FILE)
    rack = production_rack(product)
    kin = Kinematics.rack_drive(product, stroke_mm=75.0, speed_mm_s=10.0, rate_hz=100.0)   # 0.1 mm steps
    model = MultibodyModel(product)

    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (other work slows every figure)")
    positions = np.unique(kin.rack_position_mm).size
    print(f"one rack-drive run, default reading, by solver ({positions} positions), CPU s:")
    before, times = None, {}
    for label, options in SOLVERS.items():
        m = MultibodyModel(product, **options)
        run = m.solve(rack, kin)
        cpu, wall = best_time(lambda: m.predict(rack, kin), args.repeat)
        before = cpu if before is None else before
        times[label] = cpu
        print(f"  {label}: {cpu:.3f} s = {cpu / before:.2f} x before, {cpu / TARGET_S:.2f} x the "
              f"{TARGET_S} s target (wall {wall:.3f} s); iterations median {np.median(run.iterations):.0f}, "
              f"max {run.iterations.max()}")
    default = list(SOLVERS)[-1]
    print(f"  the default against the solver it replaced: {times[default] / times[PREVIOUS]:.2f} x")
    for label, facet in (("K per node of chord facets (default)", CHORD_FACET_MM), ("K per whole flank", None)):
        m = MultibodyModel(product, facet_size_mm=facet)
        run = m.solve(rack, kin)
        cpu, wall = best_time(lambda: m.predict(rack, kin), args.repeat)
        print(f"one rack-drive run, {label}: {kin.time_s.size} samples ({positions} positions), "
              f"{m.nodes} nodes per loaded interval")
        print(f"  CPU time {cpu:.3f} s = {cpu / TARGET_S:.2f} x the {TARGET_S} s target (wall {wall:.3f} s); "
              f"Newton iterations median {np.median(run.iterations):.0f}, max {run.iterations.max()}, "
              f"converged {run.converged.mean():.0%}")
    cpu, _ = best_time(lambda: model.predict(rack, kin), args.repeat)

    pinion = Kinematics.pinion_drive(product, stroke_mm=75.0)
    print(f"one pinion-drive run ({pinion.time_s.size} samples, each its own position), CPU s:")
    pinion_times = {}
    for label in (next(iter(SOLVERS)), PREVIOUS, list(SOLVERS)[-1]):
        m = MultibodyModel(product, **SOLVERS[label])
        tp, _ = best_time(lambda: m.predict(rack, pinion, drive="pinion_drive"), max(1, args.repeat // 2))
        pinion_times[label] = tp
        print(f"  {label}: {tp:.3f} s")
    ratio = pinion_times[list(SOLVERS)[-1]] / pinion_times[PREVIOUS]
    print(f"  the default against the solver it replaced: {ratio:.2f} x")

    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": os.pathsep.join(
            [str(Path(__file__).parents[1]), str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])}
        first, cached = (float(subprocess.run([sys.executable, "-c", COLD_PROCESS], env=env, check=True,
                                              capture_output=True, text=True).stdout) for _ in range(2))
    print(f"a new process, imports and its first run: {first:.2f} s CPU compiling the kernel (empty numba "
          f"cache), {cached:.2f} s with the kernel cached; every later run {cpu:.3f} s")

    print("cost against Gauss nodes per loaded interval (0.1 mm steps), CPU s:")
    for nodes in (2, 4, 8, 16):
        m = MultibodyModel(product, nodes=nodes)
        tp, _ = best_time(lambda: m.predict(rack, kin), max(1, args.repeat // 2))
        print(f"  {nodes:4d} nodes: {tp:.3f} s, {tp / positions * 1e6:6.1f} µs per position")

    print("cost against rack positions (4 nodes; both strokes share each position), CPU s:")
    for step in (0.4, 0.2, 0.1, 0.05, 0.025):
        k = Kinematics.rack_drive(product, stroke_mm=75.0, speed_mm_s=step * 100.0, rate_hz=100.0)
        n_pos = np.unique(k.rack_position_mm).size
        ts, _ = best_time(lambda: model.predict(rack, k), max(1, args.repeat // 2))
        print(f"  {step:5.3f} mm steps, {n_pos:5d} positions: {ts:.3f} s, {ts / n_pos * 1e6:6.1f} µs per position")

    sample = np.unique(kin.rack_position_mm)[::10]
    c0 = time.process_time()
    per_position_newton(model, rack, sample)
    per = (time.process_time() - c0) / sample.size
    numpy_batch, _ = best_time(lambda: MultibodyModel(product, kernel="numpy").predict(rack, kin), args.repeat)
    print(f"alternative, one warm-started Newton per position (numpy balances): {per * 1e6:.0f} µs per "
          f"position (CPU), {per * positions:.2f} s per run ({per * positions / numpy_batch:.1f} x the "
          f"batched run with numpy balances)")


if __name__ == "__main__":
    main()
