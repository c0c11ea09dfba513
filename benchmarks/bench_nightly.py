"""End to end: ``rackqc nightly`` on a generated day of production, against the 10-minute limit.

    python benchmarks/bench_nightly.py [--sets 200,2000,20000] [--model all|analytical] [--no-diagnose]
                                       [--dask local] [--plants DIR] [--keep]

A plant line makes about 2,000 gear sets a day (a rack-drive and a pinion-drive
run each, about 4 % re-tested, every CMM report and the product file), and the
nightly job must take them in under 10 minutes on 2 cores. For each N the
benchmark generates (or reuses, from ``--plants``) a plant of N gear sets, copies
its inbox into an empty store and runs ``python -m rackqc.cli nightly`` on it as
a child process, as the plant's scheduler would. It prints the wall time as a
ratio to the limit scaled to N (600 s × N / 2,000), the CPU time (of the
nightly process, and of its whole process tree with the worker pools, sampled:
half of it is what the run would take on 2 idle cores if it kept both busy), the time at
which each stage reported its summary line, each stage's share of the wall time and of the
tree's CPU time (ingest, compute, quality, diagnose; compute split into the analytical and
the multibody model by the CPU seconds of their jobs, which the compute line reports), the
peak memory (the largest process, from ``getrusage(RUSAGE_CHILDREN)``, and the whole process
tree, sampled), and the load average of the machine before and after, since the VM is shared.

Linearity: with several sizes it prints each one's wall and CPU seconds per gear set against
the first size's. ``--dask local`` computes on a Dask LocalCluster (``rackqc nightly --dask``);
``--no-diagnose`` (and ``--model analytical``) leave out the stages whose cost keeps the
largest sizes out of a session, so that ingest, compute and quality can be shown linear at
20,000 gear sets. Generated plants are kept in ``--plants`` and reused (generating costs
39–85 ms a gear set at load 8–10, printed when it happens).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime, timedelta
from pathlib import Path

import psutil

LIMIT_S = 600.0
LIMIT_SETS = 2000
#: A stage's summary line (``rackqc nightly`` prints one per stage it ran); other lines (a Python
#: warning, "warning: …") are kept in ``warnings`` and printed, not taken for a stage.
_STAGE_LINE = re.compile(r"^(?P<stage>ingest|compute|quality|diagnose): ")
_MODEL_CPU = re.compile(r"(?P<model>[a-z_]+) (?P<s>[0-9.]+) s")
#: The compute line's "runs predicted 412 analytical, 412 multibody, 0 errors": runs per model.
_MODEL_RUNS = re.compile(r"(?P<n>[0-9]+) (?P<model>[a-z_]+)")


#: The generated plants' last day. Ingest quarantines a bench log stamped more than two days after the
#: computer's clock (a station's wrong clock), and the generator measures 120 gear sets a day: 20,000
#: from its default first day (2026-11-30) would run into 2027. Each plant starts as many days before
#: this as it needs, so that it lies in the past whatever its size.
PLANT_END = datetime(2026, 12, 20, 6, 0)
SETS_PER_DAY = 120


def plant_inbox(plants: Path, n_sets: int, seed: int) -> Path:
    """The inbox of a generated plant of ``n_sets`` ending on :data:`PLANT_END`, generated once and reused."""
    out = plants / f"plant-{n_sets}-seed{seed}-to-{PLANT_END:%Y%m%d}"
    if not (out / "truth.json").exists():
        from rackqc.sample_data.plant import generate_plant

        print(f"generating {n_sets} gear sets into {out} ...", flush=True)
        start = time.perf_counter()
        first = PLANT_END - timedelta(days=math.ceil(n_sets / SETS_PER_DAY))
        generate_plant(out, n_sets=n_sets, seed=seed, overwrite=True, start=first, sets_per_day=SETS_PER_DAY)
        took = time.perf_counter() - start
        print(f"    generated in {took:.0f} s ({took / n_sets * 1e3:.0f} ms a gear set)", flush=True)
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


def stage_shares(stages: list[tuple[str, float, float]], wall: float, cpu: float) -> list[tuple[str, float, float, float, float]]:
    """(stage, seconds, share of the wall time, CPU seconds, share of the CPU time) from the wall time
    and the tree's CPU time at which each stage printed its summary: a stage runs from the previous
    stage's line (the first from the start, with the imports); the last line's CPU to the end is the
    shutdown's and counts to no stage."""
    out, previous, previous_cpu = [], 0.0, 0.0
    for stage, at, at_cpu in stages:
        out.append((stage, at - previous, (at - previous) / wall, at_cpu - previous_cpu,
                    (at_cpu - previous_cpu) / cpu if cpu else 0.0))
        previous, previous_cpu = at, at_cpu
    return out


def cpu_per_run(line: str) -> dict[str, tuple[int, float]]:
    """Model -> (runs predicted, CPU seconds of their jobs in the workers: read, predict, write) from
    the compute line (rackqc.cli.console), the figure that says what one run of a model costs in the night."""
    if "runs predicted " not in line or "; CPU by model, " not in line:
        return {}
    counts = line.split("runs predicted ", 1)[1].split(" errors", 1)[0].rsplit(",", 1)[0]
    runs = {m["model"]: int(m["n"]) for m in _MODEL_RUNS.finditer(counts)}
    cpu = {m["model"]: float(m["s"]) for m in _MODEL_CPU.finditer(line.split("; CPU by model, ", 1)[1])}
    return {model: (runs[model], cpu[model]) for model in cpu if runs.get(model)}


def split_compute(shares: list[tuple], model_cpu: dict[str, float]) -> list[tuple]:
    """The compute stage's row as one row per model, its wall and CPU time split in proportion to
    the CPU seconds of each model's jobs (the compute line's "CPU by model")."""
    total = sum(model_cpu.values())
    out = []
    for row in shares:
        if row[0] != "compute" or not total:
            out.append(row)
            continue
        out += [(f"compute {model}", *(v * s / total for v in row[1:])) for model, s in sorted(model_cpu.items())]
    return out


def run_nightly(inbox: Path, work: Path, model: str = "all", diagnose: bool = True, dask: str | None = None) -> dict:
    """One nightly run on a copy of ``inbox`` in an empty store; times, memory and stage marks."""
    box, data = work / "inbox", work / "data"
    shutil.copytree(inbox, box)
    load_before = os.getloadavg()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    command = [sys.executable, "-m", "rackqc.cli", "nightly", str(box), "--data", str(data), "--model", model]
    command += [] if diagnose else ["--no-diagnose"]
    command += ["--dask", dask] if dask else []
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    stages: list[tuple[str, float, float]] = []
    lines: list[str] = []
    warnings: list[str] = []
    model_cpu: dict[str, float] = {}
    per_run: dict[str, tuple[int, float]] = {}
    watched, peak_tree, tree_cpu, lock = psutil.Process(proc.pid), 0, {}, threading.Lock()

    def read_stderr() -> None:
        for line in proc.stderr:
            lines.append(line.rstrip())
            if line.startswith("warning:"):
                warnings.append(line.rstrip())
            if match := _STAGE_LINE.match(line):
                with lock:                  # the tree's CPU when the stage ended, sampled now
                    sample_tree(watched, tree_cpu)
                    stages.append((match["stage"], time.perf_counter() - start, sum(tree_cpu.values())))
                if match["stage"] == "compute" and "; CPU by model, " in line:
                    model_cpu.update((m["model"], float(m["s"])) for m in
                                     _MODEL_CPU.finditer(line.split("; CPU by model, ", 1)[1]))
                    per_run.update(cpu_per_run(line))

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    while proc.poll() is None:
        with lock:
            peak_tree = max(peak_tree, sample_tree(watched, tree_cpu))
        time.sleep(0.2)
    wall = time.perf_counter() - start
    reader.join()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {
        "exit": proc.returncode, "wall": wall, "stages": stages, "tail": lines[-8:], "model_cpu": model_cpu,
        "per_run": per_run,
        "warnings": warnings,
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
    parser.add_argument("--no-diagnose", dest="diagnose", action="store_false",
                        help="leave out the diagnosis stage (rackqc nightly --no-diagnose)")
    parser.add_argument("--dask", default=None, help="compute on this Dask cluster: local for a LocalCluster")
    parser.add_argument("--keep", action="store_true", help="keep each run's store (printed) for inspection")
    args = parser.parse_args()
    night = f"--model {args.model}" + ("" if args.diagnose else " --no-diagnose") + (f" --dask {args.dask}" if args.dask else "")
    rows = []
    for n in (int(s) for s in args.sets.split(",")):
        inbox = plant_inbox(args.plants, n, args.seed)
        files = sum(1 for p in inbox.rglob("*") if p.is_file())
        work = Path(tempfile.mkdtemp(prefix=f"rackqc-bench-nightly-{n}-"))
        try:
            r = run_nightly(inbox, work, args.model, args.diagnose, args.dask)
        finally:
            if args.keep:
                print(f"store kept in {work}")
            else:
                shutil.rmtree(work, ignore_errors=True)
        limit = LIMIT_S * n / LIMIT_SETS
        marks = ", ".join(f"{stage} done {t:.0f} s" for stage, t, _ in r["stages"])
        print(f"{n} gear sets ({files} files), {night}: exit {r['exit']}, wall {r['wall']:.0f} s = {r['wall'] / limit:.2f}× "
              f"the limit of {limit:.0f} s; {marks}")
        print(f"    CPU: {r['cpu']:.0f} s in the nightly process, {r['tree_cpu']:.0f} s in its whole process tree "
              f"(on 2 idle cores at best {r['tree_cpu'] / 2:.0f} s = {r['tree_cpu'] / 2 / limit:.2f}× the limit)")
        print(f"    peak memory: {r['peak_process_mb']:.0f} MB largest process, {r['peak_tree_mb']:.0f} MB process tree; "
              f"load average {r['load_before'][0]:.1f} before, {r['load_after'][0]:.1f} after")
        rows_of = split_compute(stage_shares(r["stages"], r["wall"], r["tree_cpu"]), r["model_cpu"])
        print("    stage shares: " + "; ".join(f"{stage} {t:.0f} s wall ({share:.0%}), {c:.0f} s CPU ({c_share:.0%})"
                                           for stage, t, share, c, c_share in rows_of))
        if r["per_run"]:
            print("    compute jobs' CPU by model (read, predict, write; in the workers): " + "; ".join(
                f"{model} {cpu:.1f} s over {runs} runs = {cpu / runs:.3f} s a run"
                for model, (runs, cpu) in sorted(r["per_run"].items())))
        for w in dict.fromkeys(r["warnings"]):        # each once, in order
            print(f"    the night's {w}")
        if r["exit"] not in (0, 3, 4):
            print("\n".join(r["tail"]))
        rows.append((n, r))
    if len(rows) > 1:
        n0, r0 = rows[0]
        for n, r in rows:
            print(f"linearity {n} gear sets: {r['wall'] / n * 1e3:.0f} ms wall and {r['tree_cpu'] / n * 1e3:.0f} ms CPU "
                  f"a gear set, ×{r['wall'] / n / (r0['wall'] / n0):.2f} and ×{r['tree_cpu'] / n / (r0['tree_cpu'] / n0):.2f} "
                  f"those of {n0}")


if __name__ == "__main__":
    main()
