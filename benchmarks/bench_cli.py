"""Speed of the command line as a user meets it, against the limits of issue 18.

    python benchmarks/bench_cli.py [--sets 730000] [--repeat 3] [--store-cache DIR]

1. ``rackqc --help`` and every command's ``--help``: a fresh process each, best of
   ``--repeat``. Limit 1 s.
2. ``rackqc diagnose --serial S`` on a store of a year of a plant's gear sets: 2,000 a day
   for 365 days by default (``--sets``), the dashboard benchmark's store (``large_store``:
   two bench runs, a rack, a CMM report and stored predictions and diagnoses each; the
   last night's gear sets with the CMM values and series of a generated plant), built once
   into ``--store-cache`` and shared with ``bench_dashboard.py --store-cache``. S is
   one of that night's gear sets, diagnosed by the nightly diagnosis stage as every
   night's are. Limit 2 s, for both ways the command answers:
   - the morning's case: the night's stored diagnosis, current for these inputs, read back;
   - ``--recompute`` (also what a ``--plugin`` or a store without the night's diagnosis
     takes): the diagnosis computed now. Where its time goes is then measured part by part
     in one more fresh process: the interpreter (``python -c pass``), the imports, the
     queries that pick the gear set (its runs, its CMM report and values, stored
     predictions) and the diagnosis (the analytical baseline and the effect fits); what the
     command takes beyond them is argument parsing and printing.
3. ``rackqc list`` (gear sets, those that failed, racks, days) on the same store: timed,
   no limit set.

Printed as ratios to the limits (< 1 passes), wall and CPU time (user + system), with the
load average before and after: the wall times measure whatever else shares the cores, the
CPU times much less so.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dashboard import SETS_PER_NIGHT, cached_store  # noqa: E402  (one way to write a large store)

HELP_LIMIT_S = 1.0
DIAGNOSE_LIMIT_S = 2.0
#: Every command of the ``rackqc`` CLI with its own --help (a group's sub-command as two words).
COMMANDS = ((), ("ingest",), ("nightly",), ("compute",), ("quality",), ("export",), ("sample-data",),
            ("diagnose",), ("models",), ("list",), ("serve",), ("demo",), ("effects",), ("effects", "list"))

#: Run in a fresh process: the shares of one ``rackqc diagnose --serial`` (seconds, as JSON).
_SHARES = """
import json, sys, time
t0 = time.perf_counter()
import rackqc.cli.app, rackqc.read.explain, rackqc.read.gearset, rackqc.pipeline.diagnose
from rackqc.read.explain import diagnose_view, open_read_only, stored_versions, TEST
from rackqc.read.gearset import load_gear_set
t1 = time.perf_counter()
store = open_read_only(sys.argv[1], None)
view = load_gear_set(store, sys.argv[2])
versions = stored_versions(store, view.runs[TEST].run_id)
t2 = time.perf_counter()
diagnose_view(view, "analytical", None, versions)
t3 = time.perf_counter()
print(json.dumps({"imports": t1 - t0, "query": t2 - t1, "diagnosis": t3 - t2}))
"""


def timed(argv: list[str], repeat: int) -> tuple[float, float]:
    """Best wall time and best CPU time (user + system, s) of ``argv`` over ``repeat`` fresh processes.

    CPU time is what a busy machine does not inflate: on an idle one a command's start, one
    process on one core, takes about its CPU time in wall time too."""
    best_wall = best_cpu = float("inf")
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run(argv, capture_output=True, text=True, env=_env())
        best_wall = min(best_wall, time.perf_counter() - t0)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        best_cpu = min(best_cpu, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        if done.returncode != 0:
            raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}):\n{done.stderr}")
    return best_wall, best_cpu


def rackqc(*args: str, repeat: int) -> tuple[float, float]:
    """:func:`timed` of ``python -m rackqc.cli ARGS``."""
    return timed([sys.executable, "-m", "rackqc.cli", *args], repeat)


def _env() -> dict:
    return {k: v for k, v in os.environ.items() if not k.startswith("RACKQC_")} | {"COLUMNS": "100"}


def load() -> float:
    return os.getloadavg()[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=365 * SETS_PER_NIGHT,
                        help="gear sets in the store (default: a year, 2,000 a day for 365 days)")
    parser.add_argument("--store-cache", type=Path, default=None,
                        help="folder that keeps the store between runs (bench_dashboard.py's, shared)")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"load average before: {load():.2f}")

    bare_wall, bare_cpu = timed([sys.executable, "-c", "pass"], args.repeat)
    print(f"python -c pass: wall {bare_wall:.3f} s, CPU {bare_cpu:.3f} s")
    helps = {" ".join(("rackqc", *c, "--help")): rackqc(*c, "--help", repeat=args.repeat) for c in COMMANDS}
    for name, (w, c) in helps.items():
        print(f"  {name:32s} wall {w:.3f} s  CPU {c:.3f} s   ratio to {HELP_LIMIT_S:g} s: "
              f"wall {w / HELP_LIMIT_S:.2f}, CPU {c / HELP_LIMIT_S:.2f}")
    worst_wall, worst_cpu = (max(t[i] for t in helps.values()) for i in (0, 1))
    print(f"--help: worst wall {worst_wall:.3f} s (ratio {worst_wall / HELP_LIMIT_S:.2f}), worst CPU "
          f"{worst_cpu:.3f} s (ratio {worst_cpu / HELP_LIMIT_S:.2f}) -> "
          f"{'within' if worst_wall <= HELP_LIMIT_S else 'OVER'} the limit in wall time")

    from rackqc.pipeline.stages import run_diagnose_stage

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cwd = os.getcwd()
        os.chdir(work)                     # the demo writes nothing outside its data folder, but be sure
        try:
            data, built, reused = cached_store(args.store_cache, work, args.sets, SETS_PER_NIGHT)
            print(f"store of {args.sets} gear sets " + ("reused from " + str(data) if reused else
                                                       f"written in {built:.0f} s"))
        finally:
            os.chdir(cwd)
        serial = f"GS-{args.sets - 1:07d}"
        run_diagnose_stage(data, None, [serial], workers=1)
        stored, stored_cpu = rackqc("diagnose", "--serial", serial, "--data", str(data), repeat=args.repeat)
        total, total_cpu = rackqc("diagnose", "--serial", serial, "--recompute", "--data", str(data),
                                  repeat=args.repeat)
        listed = {what: rackqc("list", *what.split(), "--data", str(data), repeat=args.repeat)
                  for what in ("gear-sets", "gear-sets --verdict fail", "racks", "days")}
        shares = json.loads(subprocess.run([sys.executable, "-c", _SHARES, str(data), serial], check=True,
                                           capture_output=True, text=True, env=_env()).stdout)
    print(f"rackqc diagnose --serial {serial} on {args.sets} gear sets, the night's stored diagnosis: wall "
          f"{stored:.3f} s, CPU {stored_cpu:.3f} s; ratio to {DIAGNOSE_LIMIT_S:g} s: wall {stored / DIAGNOSE_LIMIT_S:.2f}, "
          f"CPU {stored_cpu / DIAGNOSE_LIMIT_S:.2f} -> {'within' if stored <= DIAGNOSE_LIMIT_S else 'OVER'} the limit "
          "in wall time")
    print(f"rackqc diagnose --serial {serial} --recompute: wall {total:.3f} s, CPU {total_cpu:.3f} s; "
          f"ratio to {DIAGNOSE_LIMIT_S:g} s: wall {total / DIAGNOSE_LIMIT_S:.2f}, CPU {total_cpu / DIAGNOSE_LIMIT_S:.2f} "
          f"-> {'within' if total <= DIAGNOSE_LIMIT_S else 'OVER'} the limit in wall time")
    # The shares are wall times of one other process, so they are scaled to add up to its total.
    measured = bare_wall + sum(shares.values())
    print(f"  shares of one process ({measured:.3f} s wall, measured part by part):")
    for part, seconds in (("interpreter", bare_wall), ("imports", shares["imports"]), ("query", shares["query"]),
                          ("diagnosis", shares["diagnosis"])):
        print(f"  {part:12s} {seconds:.3f} s  {100 * seconds / measured:5.1f} %")
    print(f"  (the command's wall time beyond these parts, printing and argument parsing: "
          f"{max(total - measured, 0.0):.3f} s)")
    for what, (w, c) in listed.items():
        print(f"rackqc list {what} on {args.sets} gear sets: wall {w:.3f} s, CPU {c:.3f} s (no limit set)")
    print(f"load average after: {load():.2f}")


if __name__ == "__main__":
    main()
