"""End to end: ``rackqc nightly`` on a generated day of production, against the 10-minute limit.

    python benchmarks/bench_nightly.py [--sets 200,2000] [--model all|analytical] [--plants DIR] [--keep]

A plant line makes about 2,000 gear sets a day (a rack-drive and a pinion-drive
run each, about 4 % re-tested, every CMM report and the product file), and the
nightly job must take them in under 10 minutes on 2 cores. For each N the
benchmark generates (or reuses, from ``--plants``) a plant of N gear sets, copies
its inbox into an empty store and runs ``python -m rackqc.cli nightly`` on it as
a child process, as the plant's scheduler would. It prints the wall time as a
ratio to the limit scaled to N (600 s × N / 2,000), the CPU time (of the
nightly process, and of its whole process tree with the worker pools, sampled:
half of it is what the run would take on 2 idle cores if it kept both busy), the time at
which each stage reported its summary line and each stage's share of the wall time
(ingest, compute with both models or ``--model analytical``, quality, diagnose), the peak memory (the largest process,
from ``getrusage(RUSAGE_CHILDREN)``, and the whole process tree, sampled), and
the load average of the machine before and after, since the VM is shared.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

LIMIT_S = 600.0
LIMIT_SETS = 2000
_STAGE_LINE = re.compile(r"^(?P<stage>[a-z_]+): ")


def plant_inbox(plants: Path, n_sets: int, seed: int) -> Path:
    """The inbox of a generated plant of ``n_sets``, generated once and reused."""
    out = plants / f"plant-{n_sets}-seed{seed}"
    if not (out / "truth.json").exists():
        from rackqc.sample_data.plant import generate_plant

        print(f"generating {n_sets} gear sets into {out} ...", flush=True)
        generate_plant(out, n_sets=n_sets, seed=seed, overwrite=True)
    return out / "inbox"


def sample_tree(proc: psutil.Process, cpu: dict[int, float]) -> int:
    """Resident memory of a process and all its descendants, in bytes (0 once gone); records in
    ``cpu`` each one's CPU seconds so far (worker processes are not reaped by us, so getrusage misses them)."""
    total = 0
    try:
        tree = [proc, *proc.children(recursive=True)]
    except psutil.NoSuchProcess:
        return 0
    for p in tree:
        try:
            with p.oneshot():
                total += p.memory_info().rss
                times = p.cpu_times()
            cpu[p.pid] = max(cpu.get(p.pid, 0.0), times.user + times.system)
        except psutil.NoSuchProcess:
            pass
    return total


def stage_shares(stages: list[tuple[str, float]], wall: float) -> list[tuple[str, float, float]]:
    """(stage, seconds, share of the wall time) from the times at which each stage printed its summary:
    a stage's time runs from the previous stage's line (the first from the start, with the imports)."""
    out, previous = [], 0.0
    for stage, at in stages:
        out.append((stage, at - previous, (at - previous) / wall))
        previous = at
    return out


def run_nightly(inbox: Path, work: Path, model: str = "all") -> dict:
    """One nightly run on a copy of ``inbox`` in an empty store; times, memory and stage marks."""
    box, data = work / "inbox", work / "data"
    shutil.copytree(inbox, box)
    load_before = os.getloadavg()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "rackqc.cli", "nightly", str(box), "--data", str(data),
                             "--model", model],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    stages: list[tuple[str, float]] = []
    lines: list[str] = []

    def read_stderr() -> None:
        for line in proc.stderr:
            lines.append(line.rstrip())
            if match := _STAGE_LINE.match(line):
                stages.append((match["stage"], time.perf_counter() - start))

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    watched, peak_tree, tree_cpu = psutil.Process(proc.pid), 0, {}
    while proc.poll() is None:
        peak_tree = max(peak_tree, sample_tree(watched, tree_cpu))
        time.sleep(0.2)
    wall = time.perf_counter() - start
    reader.join()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {
        "exit": proc.returncode, "wall": wall, "stages": stages, "tail": lines[-8:],
        "cpu": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        # Sampled every 0.2 s, so each worker's last 0.2 s may be missing: a lower bound.
        "tree_cpu": sum(tree_cpu.values()),
        # ru_maxrss of children: the largest single descendant that was waited for, in KiB on Linux.
        "peak_process_mb": after.ru_maxrss / 1024, "peak_tree_mb": peak_tree / 2**20,
        "load_before": load_before, "load_after": os.getloadavg(),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sets", default="200,2000", help="comma-separated numbers of gear sets")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--plants", type=Path, default=Path(tempfile.gettempdir()) / "rackqc-nightly-plants",
                        help="where generated plants are kept and reused")
    parser.add_argument("--model", default="all", choices=["all", "analytical"],
                        help="the nightly's models: both (the default) or the analytical one alone")
    parser.add_argument("--keep", action="store_true", help="keep each run's store (printed) for inspection")
    args = parser.parse_args()
    rows = []
    for n in (int(s) for s in args.sets.split(",")):
        inbox = plant_inbox(args.plants, n, args.seed)
        files = sum(1 for p in inbox.rglob("*") if p.is_file())
        work = Path(tempfile.mkdtemp(prefix=f"rackqc-bench-nightly-{n}-"))
        try:
            r = run_nightly(inbox, work, args.model)
        finally:
            if args.keep:
                print(f"store kept in {work}")
            else:
                shutil.rmtree(work, ignore_errors=True)
        limit = LIMIT_S * n / LIMIT_SETS
        marks = ", ".join(f"{stage} done {t:.0f} s" for stage, t in r["stages"])
        print(f"{n} gear sets ({files} files), --model {args.model}: exit {r['exit']}, wall {r['wall']:.0f} s = {r['wall'] / limit:.2f}× "
              f"the limit of {limit:.0f} s; {marks}")
        print(f"    CPU: {r['cpu']:.0f} s in the nightly process, {r['tree_cpu']:.0f} s in its whole process tree "
              f"(on 2 idle cores at best {r['tree_cpu'] / 2:.0f} s = {r['tree_cpu'] / 2 / limit:.2f}× the limit)")
        print(f"    peak memory: {r['peak_process_mb']:.0f} MB largest process, {r['peak_tree_mb']:.0f} MB process tree; "
              f"load average {r['load_before'][0]:.1f} before, {r['load_after'][0]:.1f} after")
        shares = ", ".join(f"{stage} {t:.0f} s ({share:.0%})" for stage, t, share in stage_shares(r["stages"], r["wall"]))
        print(f"    stage shares of the wall time: {shares}")
        if r["exit"] not in (0, 3, 4):
            print("\n".join(r["tail"]))
        rows.append((n, r))
    if len(rows) > 1:
        (n0, r0), (n1, r1) = rows[0], rows[-1]
        print(f"growth {n0} -> {n1} gear sets: ×{n1 / n0:.0f} sets, ×{r1['wall'] / r0['wall']:.1f} wall time")


if __name__ == "__main__":
    main()
