"""The tolerance Monte Carlo: yield per ISO 1328-1 class and for the plant, failure shares, what-if.

Every process (a class, the plant as fitted, the plant with one characteristic
at a class) draws its racks from the same standard-normal draws
(:class:`~rackqc.design.scatter.Latent`, common random numbers), so two classes
differ by their accuracy alone. Each rack is predicted with the analytical
model (seed §5) on the quality stage's nominal cycles and judged with its
four functional checks (:mod:`rackqc.design.judge`) after adding the bench
residual: what the plant's bench showed beyond the model on the checked
quantity itself (measured minus predicted peak-to-peak, or band min and max,
of one of its gear sets, drawn at random: sensor noise, effects the model
leaves out, the CMM's error on the rack the model was given).

Yield: the share of racks whose four checks pass, among those judged (an
unknown, a rack the model could not take, is neither). Its interval is the
Wilson score interval of a binomial share at 95 %: the Monte Carlo's own
sampling error, which ``--samples`` shrinks as 1/√n.

Share of the failures (part 2 of issue 19): per group of :func:`scatter.groups`
(a kind's level and per-space scatter, or its trend along the rack), the share
of the failing racks that pass when that group alone is made to the drawing,
the rest and the bench residual as drawn. A simpler estimator than Sobol
indices, chosen because the plant's characteristics are correlated (Sobol
indices assume independent inputs): it answers "how many failures would
perfecting this remove". Shares need not add to 100 %: a rack failing on two
characteristics at once is removed by neither alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from rackqc.design import judge, scatter
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.analytical import predict_population
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.quality.judge import NOMINAL_TESTS

#: Racks per block: each block's predicted channels (about 2,000 samples a rack, four channels) stay
#: near 60 MB, and the progress bar moves every block.
BLOCK = 2000
#: Blocks in flight at once: numpy releases the GIL in the model's array work, so two threads
#: use both cores of a small machine.
THREADS = 2
#: The ISO 1328-1 classes a tolerance run tries by default.
DEFAULT_CLASSES = tuple(range(4, 12))
Z95 = 1.959963984540054


def wilson_interval(passed: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial share (95 % for the default z); (nan, nan) for n = 0."""
    if n == 0:
        return (math.nan, math.nan)
    p = passed / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class Process:
    """How a set of racks is made: kind -> scale of the plant's deviations (scatter.draw_racks)."""

    label: str
    scales: Mapping[str, float]
    flank_class: int | None = None


@dataclass
class Tally:
    """What the Monte Carlo counted for one process."""

    label: str
    flank_class: int | None
    racks: int = 0
    passed: int = 0
    failed: int = 0
    unknown: int = 0
    fail_by_check: dict[str, int] = field(default_factory=lambda: {c: 0 for c in judge.FUNCTIONAL})
    removed_by_perfect: dict[str, int] | None = None

    @property
    def judged(self) -> int:
        return self.passed + self.failed

    @property
    def yield_(self) -> float:
        return self.passed / self.judged if self.judged else math.nan

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.passed, self.judged)

    def shares(self) -> dict[str, float] | None:
        """Group -> share of this process's failures that perfecting the group alone removes."""
        if self.removed_by_perfect is None or not self.failed:
            return None
        return {g: n / self.failed for g, n in self.removed_by_perfect.items()}

    def as_dict(self) -> dict:
        lo, hi = self.interval
        return {"label": self.label, "class": self.flank_class, "racks": self.racks, "judged": self.judged,
                "passed": self.passed, "failed": self.failed, "unknown": self.unknown, "yield": _num(self.yield_),
                "interval": [_num(lo), _num(hi)], "fail_by_check": dict(self.fail_by_check),
                "failure_shares": self.shares()}

    def add(self, verdicts: judge.Verdicts) -> None:
        self.racks += len(verdicts.passed)
        self.passed += int(verdicts.passed.sum())
        self.failed += int(verdicts.any_fail.sum())
        self.unknown += int((verdicts.any_unknown & ~verdicts.any_fail).sum())
        for c in judge.FUNCTIONAL:
            self.fail_by_check[c] += int(verdicts.fail[c].sum())


def _num(x: float):
    return None if x is None or not math.isfinite(x) else float(x)


def predict_checked(product: Product, racks: RackGeometry, cycles: Mapping[str, Kinematics]) -> judge.Checked:
    """The analytical model (seed §5) on each nominal cycle; the quantities the checks read."""
    channels = {}
    for test, kin in cycles.items():
        predicted = predict_population(product, racks, kin).channels()
        channels |= {c: predicted[c] for c in NOMINAL_TESTS[test]}
    return judge.checked_values(product, channels, cycles)


def _judge(product, racks, cycles, residual) -> judge.Verdicts:
    checked = predict_checked(product, racks, cycles)
    return judge.verdicts(product, checked if residual is None else judge.with_residual(checked, residual))


def _residual_rows(model, latent, residual, rng) -> np.ndarray | None:
    """Each rack meets the bench through the residual of the gear set whose rack lent it its per-space
    scatter (the empirical draw: a bench residual and the CMM error in that rack's values go together),
    else of a gear set drawn at random."""
    if residual is None:
        return None
    pick = latent.pick_residual if model.empirical else rng.integers(0, len(residual), len(latent))
    return residual[pick]


def _block(product, model, processes, cycles, residual, size, seed_seq, shares_of):
    """One block of racks through every process: (verdicts per process, removed-by-perfect counts)."""
    rng = np.random.default_rng(seed_seq)
    latent = scatter.Latent.draw(model, size, rng)
    out, removed = [], None
    rows = _residual_rows(model, latent, residual, rng)          # the same in every process
    for proc in processes:
        verdicts = _judge(product, scatter.draw_racks(product, model, latent, proc.scales), cycles, rows)
        out.append(verdicts)
        if proc.label == shares_of:
            failing = np.flatnonzero(verdicts.any_fail)
            removed = {}
            for g in scatter.groups():
                if failing.size == 0:
                    removed[g] = 0
                    continue
                racks = scatter.draw_racks(product, model, latent.take(failing), proc.scales, frozenset({g}))
                again = _judge(product, racks, cycles, None if rows is None else rows[failing])
                removed[g] = int(again.passed.sum())
    return out, removed


def simulate(product: Product, model: scatter.ScatterModel, processes: Sequence[Process], n_racks: int,
             seed: int, residual: np.ndarray | None = None, shares_of: str | None = None,
             on_block: Callable[[int], None] | None = None, threads: int = THREADS) -> dict[str, Tally]:
    """``n_racks`` racks of every process, label -> Tally. residual: the plant's bench residual
    (:func:`rackqc.design.judge.with_residual`), one row per fitted rack of ``model`` (its ``rows``),
    None: the model's verdict alone; ``shares_of``: the
    label whose failure shares are counted. ``seed`` fixes every draw (the blocks' generators are
    spawned from it, so a block's racks do not depend on the threads)."""
    cycles = judge.nominal_cycles(product)
    tallies = {p.label: Tally(p.label, p.flank_class) for p in processes}
    if shares_of is not None:
        tallies[shares_of].removed_by_perfect = {g: 0 for g in scatter.groups()}
    sizes = [min(BLOCK, n_racks - start) for start in range(0, n_racks, BLOCK)]
    seeds = np.random.SeedSequence(seed).spawn(len(sizes))
    def run(i):
        return _block(product, model, processes, cycles, residual, sizes[i], seeds[i], shares_of)

    with ThreadPoolExecutor(max(1, threads)) as pool:
        for i, (verdicts, removed) in enumerate(pool.map(run, range(len(sizes)))):
            for proc, v in zip(processes, verdicts):
                tallies[proc.label].add(v)
            if removed is not None:
                for g, n in removed.items():
                    tallies[shares_of].removed_by_perfect[g] += n
            if on_block:
                on_block(sizes[i])
    return tallies


def loosest_class(tallies: Sequence[Tally], target: float) -> int | None:
    """The loosest class whose yield's interval lies at or above ``target``, as do all finer classes
    tried (a class that reaches the target only by Monte Carlo luck is not offered); None if no class does."""
    best = None
    for t in sorted((t for t in tallies if t.flank_class is not None), key=lambda t: t.flank_class):
        if not t.interval[0] >= target:
            break
        best = t.flank_class
    return best


#: Stream of the multibody sample's draws (apart from the blocks', so that its size changes nothing else).
MULTIBODY_STREAM = 19


def multibody_sample(product: Product, model: scatter.ScatterModel, process: Process, n_racks: int, seed: int,
                     residual: np.ndarray | None = None) -> dict:
    """``n_racks`` racks of ``process`` judged with the quasi-static multibody model (seed §4, about half a
    second a run) beside the analytical one, on the same racks and bench residual: how far the yield
    of the cheap model stands for the full one's."""
    from rackqc.physics.multibody import MultibodyModel

    rng = np.random.default_rng(np.random.SeedSequence([seed, MULTIBODY_STREAM]))
    latent = scatter.Latent.draw(model, n_racks, rng)
    racks = scatter.draw_racks(product, model, latent, process.scales)
    cycles = judge.nominal_cycles(product)
    multibody = MultibodyModel(product)
    channels = {}
    for test, kin in cycles.items():
        runs = [multibody.predict(racks.row(i), kin, drive=test).channels() for i in range(n_racks)]
        channels |= {c: np.vstack([run[c] for run in runs]) for c in NOMINAL_TESTS[test]}
    rows = _residual_rows(model, latent, residual, rng)
    checked = judge.checked_values(product, channels, cycles)
    full = judge.verdicts(product, checked if rows is None else judge.with_residual(checked, rows))
    cheap = _judge(product, racks, cycles, rows)
    tally = Tally(f"{process.label}, multibody", process.flank_class)
    tally.add(full)
    return tally.as_dict() | {"analytical_passed": int(cheap.passed.sum()),
                              "same_verdict": int((full.passed == cheap.passed).sum())}
