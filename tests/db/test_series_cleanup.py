"""Temp files of writers killed mid-file are removed once stale; a live writer's, and anything else, are kept."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rackqc.db.series import STALE_AFTER_S, SeriesStore

# A writer that stops after each file's bytes are out, before the rename, until told to go on.
PAUSED_WRITER = """
import sys
import numpy as np
from rackqc.db import series

real = series._write_all
def paused(fd, payload):
    real(fd, payload)
    print("written", flush=True)
    sys.stdin.readline()
series._write_all = paused

store = series.SeriesStore(sys.argv[1])
for key in sys.argv[2:]:
    store.write_run("GS1", key, {"time": np.arange(10.0), "stroke": np.zeros(10), "direction": np.ones(10)})
"""


@pytest.fixture
def store(tmp_path) -> SeriesStore:
    return SeriesStore(tmp_path / "series")


def samples(n: int = 10) -> dict:
    return {"time": np.arange(float(n)), "stroke": np.zeros(n), "direction": np.ones(n)}


def temps(store: SeriesStore) -> list[Path]:
    return sorted(p for p in store.root.rglob(".*") if p.is_file())


def backdate(path: Path, seconds: float) -> None:
    then = time.time() - seconds
    os.utime(path, (then, then), follow_symlinks=False)


def test_a_live_writers_temp_is_kept_and_a_killed_writers_removed_once_stale(store):
    kept = store.write_run("GS1", "rack_drive_a", samples())
    writer = subprocess.Popen([sys.executable, "-c", PAUSED_WRITER, str(store.root), "rack_drive_b", "rack_drive_c"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline() == "written\n"
        live = temps(store)
        assert len(live) == 1 and live[0].name.startswith(".rack_drive_b.")
        assert store.remove_stale_temporaries() == [] and temps(store) == live

        writer.stdin.write("go on\n")
        writer.stdin.flush()
        assert writer.stdout.readline() == "written\n"     # the first file renamed into place, the second written
        os.kill(writer.pid, signal.SIGKILL)
    finally:
        writer.kill()
        writer.wait()
    (left,) = temps(store)
    assert left.name.startswith(".rack_drive_c.")
    assert store.remove_stale_temporaries() == []         # seconds old: it could be a live writer's

    backdate(left, STALE_AFTER_S + 60)
    assert store.remove_stale_temporaries() == [left]
    assert temps(store) == []
    assert len(store.read_run(kept)) == 10 and len(store.read_run("gear_set=GS1/rack_drive_b.parquet")) == 10


def test_only_this_stores_temp_names_in_its_gear_set_folders_are_removed(store, tmp_path):
    run = store.root / store.write_run("GS1", "rack_drive_a", samples())
    stale = run.with_name(".rack_drive_x.k3j_9x2a.tmp")
    stale.write_bytes(b"PAR1 half a file")
    outside = tmp_path / "elsewhere.parquet"
    outside.write_bytes(b"not ours")
    foreign = [
        run.with_name(".notes.tmp"),                      # no random part: not a name write_run makes
        run.with_name("rack_drive_y.k3j_9x2a.tmp"),       # not hidden
        run.with_name(".rack_drive_z.k3j_9x2a.tmp.bak"),
        store.root / ".rack_drive_x.k3j_9x2a.tmp",        # not in a gear set's folder
        store.root / "other" / ".rack_drive_x.k3j_9x2a.tmp",
    ]
    for path in foreign:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"someone else's")
    link = run.with_name(".rack_drive_l.k3j_9x2a.tmp")
    link.symlink_to(outside)
    folder = run.with_name(".rack_drive_d.k3j_9x2a.tmp")
    folder.mkdir()
    for path in [run, stale, *foreign, link, folder]:
        backdate(path, 10 * STALE_AFTER_S)

    assert store.remove_stale_temporaries() == [stale]
    assert all(p.exists() for p in foreign) and link.is_symlink() and folder.is_dir()
    assert outside.read_bytes() == b"not ours"
    assert len(store.read_run(str(run.relative_to(store.root)))) == 10


def test_a_store_without_folders_has_nothing_to_remove(store):
    assert store.remove_stale_temporaries() == []
    assert not store.root.exists()
