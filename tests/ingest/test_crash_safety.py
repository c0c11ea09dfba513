"""Killed at any point, the next ingestion finishes the job: no duplicate row, no lost file.

The plant and the kill points are drawn from one seed, printed (``pytest -s``) and given back with
``RACKQC_CRASH_SEED`` to replay a failure; every kill is asserted to have landed while the ingester
still had work, so the test never passes on fewer kills than it claims.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rackqc.sample_data.plant import generate_plant

from plantfiles import store_content
from storedump import second_database

pytestmark = pytest.mark.slow


def ingest_command(inbox: Path, data: Path, url: str) -> list[str]:
    return [sys.executable, "-m", "rackqc.cli", "ingest", str(inbox), "--data", str(data), "--db", url]


def files_in(folder: Path) -> set[str]:
    return {p.name for p in folder.rglob("*") if p.is_file() and not p.name.endswith(".error.txt")}


#: One seed for the plant and the kills: printed, and read back from the environment to replay a run.
SEED = int(os.environ.get("RACKQC_CRASH_SEED") or random.randrange(2**31))
KILLS = 4


@pytest.fixture(scope="module")
def plant(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plant")
    # 96 gear sets (about 260 files): with a worker taking 16 files a task and the inbox hashed as the
    # readers ask, a process gets through 48 gear sets' files so fast that two of four kills once
    # came after it had finished (seed 9736298); here the four kills end in the first half.
    generate_plant(out, n_sets=96, seed=SEED)
    return out / "inbox"


def test_sigkill_at_random_points_then_rerun_equals_uninterrupted(plant, tmp_path, db_url, request):
    reference_url = db_url
    ref_inbox, ref_data = tmp_path / "ref_inbox", tmp_path / "ref_data"
    shutil.copytree(plant, ref_inbox)
    subprocess.run(ingest_command(ref_inbox, ref_data, reference_url), check=True, capture_output=True)
    expected = store_content(reference_url)

    crash_url = second_database(db_url, tmp_path, request)
    inbox, data = tmp_path / "inbox", tmp_path / "data"
    shutil.copytree(plant, inbox)
    originals = files_in(plant)
    print(f"plant and kills from seed {SEED} (RACKQC_CRASH_SEED={SEED} replays them)")
    rng = random.Random(SEED)
    kills = 0
    for _ in range(KILLS):
        # Kill once a random number of further files has gone through, plus a random instant,
        # so that the kill lands inside the work (a read, a transaction, a move) and not after it.
        # At most a sixteenth of the plant's files a kill: the four end in its first half or so.
        target = len(files_in(data / "archive")) + rng.randint(1, max(1, len(originals) // 16))
        proc = subprocess.Popen(ingest_command(inbox, data, crash_url), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while proc.poll() is None and len(files_in(data / "archive")) < target and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, 0.03))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait()
    subprocess.run(ingest_command(inbox, data, crash_url), check=True, capture_output=True)

    assert kills == KILLS, f"seed {SEED}: only {kills} of {KILLS} kills landed before the ingest finished"
    assert store_content(crash_url) == expected
    # No lost file: every original is in the archive, none left behind, none duplicated.
    assert files_in(inbox) == set()
    assert files_in(data / "archive") == originals
    # No orphan samples: every visible Parquet file belongs to a committed run.
    stored = {str(p.relative_to(data / "series")) for p in (data / "series").rglob("[!.]*.parquet")}
    assert stored == {run[-1] for run in expected["runs"]}
