"""Speed of the command line as a user meets it, against the limits of issue 18.

    python benchmarks/bench_cli.py [--sets 500000] [--repeat 3]

1. ``rackqc --help`` and every command's ``--help``: a fresh process each, best of
   ``--repeat``. Limit 1 s.
2. ``rackqc diagnose --serial S`` on a store of a year of a plant's gear sets: 2,000 a day
   for 250 days by default (``--sets``), written straight into SQLite by the dashboard
   benchmark's ``large_store`` (two bench runs, a rack and a CMM report each; the last
   night's gear sets with the CMM values and series of the committed demo plant). S is
   one of that night's gear sets. Limit 2 s. The same process's time is then split in
   one fresh process: the interpreter and the imports, the queries that pick the gear
   set (its runs, its CMM report and values, stored predictions), the diagnosis (the
   analytical baseline and the effect fits), and the printing (what is left of the
   command's wall time).

Printed as ratios to the limits (< 1 passes), with the load average before and after:
the wall times measure whatever else shares the cores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dashboard import large_store  # noqa: E402  (one way to write a large store)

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


def wall(*args: str, repeat: int) -> float:
    """Best wall time (s) of ``python -m rackqc.cli ARGS`` over ``repeat`` fresh processes."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "rackqc.cli", *args], capture_output=True, text=True,
                              env=_env())
        best = min(best, time.perf_counter() - t0)
        if done.returncode != 0:
            raise SystemExit(f"rackqc {' '.join(args)} failed ({done.returncode}):\n{done.stderr}")
    return best


def interpreter(repeat: int) -> float:
    """Best wall time (s) of a bare ``python -c pass``: the part of every command no code of ours can cut."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def _env() -> dict:
    return {k: v for k, v in os.environ.items() if not k.startswith("RACKQC_")} | {"COLUMNS": "100"}


def load() -> float:
    return os.getloadavg()[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=500_000, help="gear sets in the store (default: a year, "
                                                                  "2,000 a day for 250 days)")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"load average before: {load():.2f}")

    bare = interpreter(args.repeat)
    print(f"python -c pass: {bare:.3f} s")
    helps = {" ".join(("rackqc", *c, "--help")): wall(*c, "--help", repeat=args.repeat) for c in COMMANDS}
    for name, seconds in helps.items():
        print(f"  {name:32s} {seconds:.3f} s   ratio to {HELP_LIMIT_S:g} s: {seconds / HELP_LIMIT_S:.2f}")
    worst = max(helps.values())
    print(f"--help: worst {worst:.3f} s, ratio {worst / HELP_LIMIT_S:.2f} "
          f"-> {'within' if worst <= HELP_LIMIT_S else 'OVER'} the limit")

    from rackqc.cli.demo import run_demo

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cwd = os.getcwd()
        os.chdir(work)                     # the demo writes nothing outside its data folder, but be sure
        try:
            run_demo(work / "demo")
            t0 = time.perf_counter()
            data = large_store(work, args.sets, work / "demo")
            print(f"store of {args.sets} gear sets written in {time.perf_counter() - t0:.0f} s")
        finally:
            os.chdir(cwd)
        serial = f"GS-{args.sets - 1:07d}"
        total = wall("diagnose", "--serial", serial, "--data", str(data), repeat=args.repeat)
        shares = json.loads(subprocess.run([sys.executable, "-c", _SHARES, str(data), serial], check=True,
                                           capture_output=True, text=True, env=_env()).stdout)
    printing = max(total - bare - sum(shares.values()), 0.0)
    print(f"rackqc diagnose --serial {serial} on {args.sets} gear sets: {total:.3f} s, "
          f"ratio to {DIAGNOSE_LIMIT_S:g} s: {total / DIAGNOSE_LIMIT_S:.2f} "
          f"-> {'within' if total <= DIAGNOSE_LIMIT_S else 'OVER'} the limit")
    for part, seconds in (("interpreter", bare), ("imports", shares["imports"]), ("query", shares["query"]),
                          ("diagnosis", shares["diagnosis"]), ("printing and the rest", printing)):
        print(f"  {part:22s} {seconds:.3f} s  {100 * seconds / total:5.1f} %")
    print(f"load average after: {load():.2f}")


if __name__ == "__main__":
    main()
