"""The nightly job killed (SIGKILL) in ingest, compute, quality and diagnose, then run again: the store an uninterrupted night gives.

tests/ingest/test_crash_safety.py kills ``rackqc ingest`` alone; here the whole
``rackqc nightly`` is killed once in each stage it runs: the stage is told by the
summary lines the night prints as each stage ends (``ingest: ...``, ``compute: ...``,
``quality: ...``, ``diagnose: ...``), so each kill is asserted to have landed in its stage, not
guessed from files afterwards. The final store is compared table by table, Parquet
file by Parquet file (:mod:`storedump`). The random delays come from a seed that is
printed and can be given back (``RACKQC_KILL_SEED``) to replay a failure. ``rackqc diagnose --all`` only reads: killed anywhere it
leaves the store, its files and the SQLite file byte for byte as they were.
"""

from __future__ import annotations

import hashlib
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text

from rackqc.sample_data.plant import generate_plant

from storedump import parquet_files, second_database, store_dump

pytestmark = pytest.mark.slow

N_SETS = 8
#: The stages of the night in order, each ended by its summary line (rackqc.cli.console.print_summary).
STAGES = ("ingest", "compute", "quality", "diagnose")
#: Where to kill: the stage, and how much of it must be visibly done first (fraction of predictions;
#: ingest: its first samples written; quality: compute's summary printed; diagnose: its first gear set
#: stored). Prediction files come a few ms apart: after 40 % of them the rest are still being written
#: when the kill comes.
KILL_POINTS = (("ingest", None), ("compute", 0.2), ("compute", 0.4), ("quality", None), ("diagnose", None))


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "rackqc.cli", *args]


def nightly(inbox: Path, data: Path, url: str) -> list[str]:
    """The nightly job on the analytical model alone: the multibody model would make each night
    minutes on a shared machine, and compute's crash safety is the same code for both models;
    every later stage runs as in production."""
    return cli("nightly", str(inbox), "--data", str(data), "--db", url, "--model", "analytical")


def count(folder: Path, pattern: str = "*") -> int:
    return sum(1 for p in folder.rglob(pattern) if p.is_file() and not p.name.startswith(".")) if folder.exists() else 0


@pytest.fixture(scope="module")
def plant(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plant")
    generate_plant(out, n_sets=N_SETS, seed=11)
    return out / "inbox"


@pytest.fixture(scope="module")
def sqlite_night(plant, tmp_path_factory) -> tuple[Path, Path]:
    """The plant's uninterrupted night on SQLite: (inbox, data folder), not to be changed."""
    folder = tmp_path_factory.mktemp("night")
    inbox, data = Path(shutil.copytree(plant, folder / "inbox")), folder / "data"
    _night(inbox, data, f"sqlite:///{data / 'rackqc.sqlite'}")
    return inbox, data


def _night(inbox: Path, data: Path, url: str) -> None:
    done = subprocess.run(nightly(inbox, data, url), capture_output=True)
    assert done.returncode == 0, done.stderr.decode()[-2000:]


def _kill_when(command: list[str], ready, rng: random.Random, timeout: float = 120) -> set[str] | None:
    """Start ``command``, SIGKILL it a random instant after ``ready(stages_done)``; the stages it had
    finished when it died, or None if it finished first. ``stages_done``: the stages whose summary
    line it has printed."""
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    printed: list[str] = []
    reader = threading.Thread(target=lambda: printed.extend(proc.stderr), daemon=True)
    reader.start()
    deadline = time.monotonic() + timeout
    while proc.poll() is None and not ready(_done(printed)) and time.monotonic() < deadline:
        time.sleep(0.002)
    time.sleep(rng.uniform(0.0, 0.02))
    done = None
    if proc.poll() is None:
        done = _done(printed)      # read before the kill: a line printed after it was never printed
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    reader.join(5)
    return done


def _diagnoses(url: str):
    """A function: how many diagnoses the store at ``url`` holds now (0 before the table exists)."""
    engine = create_engine(url)

    def count_rows() -> int:
        try:
            with engine.connect() as conn:
                return conn.execute(text("SELECT COUNT(*) FROM diagnoses")).scalar_one()
        except Exception:  # noqa: BLE001 - no database or no table yet: nothing diagnosed
            return 0

    count_rows.dispose = engine.dispose
    return count_rows


def _done(printed: list[str]) -> set[str]:
    return {stage for stage in STAGES for line in list(printed) if line.startswith(f"{stage}: ")}


def test_nightly_killed_in_every_stage_then_rerun_equals_uninterrupted(plant, sqlite_night, tmp_path, db_url, request):
    if db_url.startswith("sqlite"):
        ref_inbox, ref_data = sqlite_night
        ref_url = f"sqlite:///{ref_data / 'rackqc.sqlite'}"
    else:
        ref_inbox, ref_data, ref_url = tmp_path / "ref_inbox", tmp_path / "ref_data", db_url
        _night(Path(shutil.copytree(plant, ref_inbox)), ref_data, ref_url)
    expected = store_dump(ref_url, [ref_inbox, ref_data])
    expected_files = parquet_files(ref_data / "series")
    n_files, n_predictions = count(plant), count(ref_data / "series" / "predictions", "*.parquet")
    assert n_predictions >= 2 * N_SETS       # a rack_drive and a pinion_drive run of each, some tests repeated

    url = second_database(db_url, tmp_path, request)
    inbox, data = tmp_path / "inbox", tmp_path / "data"
    shutil.copytree(plant, inbox)
    seed = int(os.environ.get("RACKQC_KILL_SEED") or random.randrange(2**31))
    print(f"kill delays from seed {seed} (RACKQC_KILL_SEED={seed} replays them)")
    rng = random.Random(seed)
    landed = []
    diagnosed = _diagnoses(url)
    for stage, fraction in KILL_POINTS:
        if stage == "ingest":
            # Samples on disk, not files archived: a batch of 16 files is archived at once, and
            # after the first batch of this small inbox the rest ingests within the kill's delay.
            ready = lambda done: count(data / "series", "*.parquet") >= 1  # noqa: E731
        elif stage == "compute":
            ready = lambda done: count(data / "series" / "predictions", "*.parquet") >= fraction * n_predictions  # noqa: E731
        elif stage == "quality":
            ready = lambda done: "compute" in done  # noqa: E731
        else:       # diagnoses live in SQL alone: the first gear set's committed, the rest to come
            ready = lambda done: "quality" in done and diagnosed() >= 1  # noqa: E731
        done = _kill_when(nightly(inbox, data, url), ready, rng)
        landed.append(None if done is None else next((s for s in STAGES if s not in done), None))
    diagnosed.dispose()
    _night(inbox, data, url)

    print(f"kills landed in: {landed}")   # docs/reliability.md quotes these (pytest -s)
    assert landed == [stage for stage, _ in KILL_POINTS], f"seed {seed}: kills meant for {KILL_POINTS} landed in {landed}"
    assert store_dump(url, [inbox, data]) == expected
    assert parquet_files(data / "series") == expected_files          # none lost, none orphaned, same bytes
    assert count(inbox) == 0 and count(data / "archive") == n_files


def _snapshot(folder: Path) -> dict[str, str]:
    """Every file's hash, but SQLite's own side files: a reader killed with the database open
    leaves its -shm index (derived) and its -wal, which must then hold no frame: nothing written."""
    files = {str(p.relative_to(folder)): p for p in sorted(folder.rglob("*")) if p.is_file()}
    for name in [n for n in files if n.endswith(("-wal", "-shm"))]:
        side = files.pop(name)
        assert not name.endswith("-wal") or side.stat().st_size == 0, f"{name}: a killed reader wrote to the store"
    return {name: hashlib.sha256(p.read_bytes()).hexdigest() for name, p in files.items()}


def test_diagnose_all_killed_anywhere_leaves_the_store_untouched(sqlite_night, tmp_path):
    inbox, data = sqlite_night
    data = Path(shutil.copytree(data, tmp_path / "data"))
    url = f"sqlite:///{data / 'rackqc.sqlite'}"
    before, files = store_dump(url, [inbox, data]), _snapshot(data)
    rng = random.Random(7)
    kills = 0
    for delay in (0.3, 1.0, 2.0):    # seconds after start: imports, reading the store, diagnosing
        at = time.monotonic()
        if _kill_when(cli("diagnose", "--all", "--data", str(data), "--db", url),
                      lambda done: time.monotonic() - at >= delay, rng) is not None:
            kills += 1
        assert _snapshot(data) == files and store_dump(url, [inbox, data]) == before
    done = subprocess.run(cli("diagnose", "--all", "--json", "--data", str(data), "--db", url), capture_output=True)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    assert kills >= 2
    assert _snapshot(data) == files and store_dump(url, [inbox, data]) == before
