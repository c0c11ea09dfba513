"""Several ingesters at once, one per line, into one PostgreSQL store and one data folder.

Three OS processes ingest three inboxes together: each line has its own CMM
reports and bench logs, a gear set's two tests come from two different lines
(so two processes race to pair the same gear set), some files are delivered to
two lines (the same content twice), every line sends the product file, a broken
file reaches two lines, and one line's report has the name of another line's
different report. The store must end up exactly as if the inboxes had been
ingested one after the other, with every distinct file filed exactly once.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import create_engine, func, select
from sqlalchemy.orm import Session

from rackqc.db import models
from rackqc.pipeline.ingest.inbox import companion_owner, scan, sha256_of
from rackqc.sample_data.plant import generate_plant

from plantfiles import store_content

LINES = 3


def ingest(inbox: Path, data: Path, url: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rackqc.cli", "ingest", str(inbox), "--data", str(data),
                             "--db", url], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def deliver(plant: Path, out: Path) -> list[Path]:
    """The plant's files spread over the lines' inboxes (companions with their file); returns the inboxes."""
    items, _ = scan(plant / "inbox")
    inboxes = [out / f"line{k}" for k in range(LINES)]
    cmm = [it for it in items if it.kind in ("dfq", "calypso")]
    bench = sorted((it for it in items if it.kind in ("bench_csv", "bench_tdms")), key=lambda it: it.path.name)
    lines: dict[int, list[tuple[object, str]]] = {k: [] for k in range(LINES)}   # line -> (item, name in inbox)
    for it in (it for it in items if it.kind == "product"):
        for k in range(LINES):
            lines[k].append((it, f"products/{it.path.name}"))
    dfq = [it for it in cmm if it.kind == "dfq"]
    renamed, name_taken = dfq[-1], dfq[0]          # a report that arrives under another report's name
    for i, it in enumerate(it for it in cmm if it is not renamed):
        lines[i % LINES].append((it, f"cmm/{it.path.name}"))
        if i % 4 == 0:                             # the same report delivered to a second line
            lines[(i + 1) % LINES].append((it, f"cmm/{it.path.name}"))
    spare = next(k for k in range(LINES) if all(name != f"cmm/{name_taken.path.name}" for _, name in lines[k]))
    lines[spare].append((renamed, f"cmm/{name_taken.path.name}"))
    serials = sorted({it.path.name.split("_")[0] for it in bench})
    for i, it in enumerate(bench):
        k = serials.index(it.path.name.split("_")[0])
        test_line = (k + (0 if "_rack_drive" in it.path.name else 1)) % LINES   # two lines pair one gear set
        lines[test_line].append((it, f"bench/{it.path.name}"))
        if i % 5 == 0:
            lines[(test_line + 2) % LINES].append((it, f"bench/{it.path.name}"))
    for box, placed in zip(inboxes, lines.values()):
        for it, name in placed:
            target = box / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(it.path, target)
            for companion in it.companions:
                shutil.copy(companion, target.with_name(companion.name))
    broken = next(it for it in bench if it.kind == "bench_csv").path.read_bytes()
    cut = broken.index(b",", len(broken) // 2) + 1              # ends inside a data row
    for box in inboxes[1:]:
        (box / "bench" / "GS-broken_rack_drive.csv").write_bytes(broken[:cut])
    return inboxes


def files_by_sha(folder: Path) -> list[str]:
    return sorted(sha256_of(p) for p in folder.rglob("*") if p.is_file() and not p.name.endswith(".error.txt"))


@pytest.fixture(scope="module")
def plant(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plant")
    generate_plant(out, n_sets=12, seed=5)
    return out


# PostgreSQL only: a SQLite store takes one ingester at a time (docs/ingest.md, "Several lines").
@pytest.mark.postgres
@pytest.mark.parametrize("db_url", ["postgres"], indirect=True)
def test_three_lines_ingesting_at_once_store_what_one_after_another_stores(plant, tmp_path, db_url):
    inboxes = deliver(plant, tmp_path / "delivered")
    inputs = {sha256_of(p): p for box in inboxes for p in box.rglob("*") if p.is_file()}
    bad = {sha for sha, p in inputs.items() if "broken" in p.name}

    sequential = f"sqlite:///{tmp_path / 'sequential.sqlite'}"
    for k, box in enumerate(inboxes):
        shutil.copytree(box, tmp_path / f"seq{k}")
        ingest(tmp_path / f"seq{k}", tmp_path / "seq-data", sequential).wait()
    expected = store_content(sequential)

    data = tmp_path / "data"
    procs = [ingest(box, data, db_url) for box in inboxes]
    errors = [p.communicate()[1] for p in procs]
    codes = [p.returncode for p in procs]
    left = [str(p) for box in inboxes for p in box.rglob("*") if p.is_file()]

    assert codes == [0, 3, 3], errors                # the broken file quarantined on both lines that got it
    assert store_content(db_url) == expected
    # Nothing lost, nothing twice: every distinct file is filed exactly once, every inbox is empty.
    assert left == []
    assert files_by_sha(data / "archive") == sorted(set(inputs) - bad)
    assert files_by_sha(data / "quarantine") == sorted(bad)
    engine = create_engine(db_url)
    with Session(engine) as s:
        log = s.execute(select(models.IngestLog.sha256, models.IngestLog.status)).all()
        runs = s.execute(select(models.BenchRun.gear_set_serial, models.BenchRun.test,
                                models.BenchRun.started_at)).all()
        pairs = set(s.execute(select(models.GearSet.serial, models.GearSet.rack_serial,
                                     models.GearSet.pinion_serial)).all())
        n_racks = s.scalar(select(func.count()).select_from(models.Rack))
    engine.dispose()
    assert sorted(sha for sha, _ in log) == sorted(sha for sha, p in inputs.items() if companion_owner(p) is None)
    assert {sha for sha, status in log if status == "quarantined"} == bad
    n_bench = sum(1 for sha, p in inputs.items() if sha not in bad and p.parent.name == "bench")
    assert len(runs) == len(set(runs)) == n_bench
    truth = json.loads((plant / "truth.json").read_text())
    assert pairs == {(serial, gs["rack_serial"], gs["pinion_serial"]) for serial, gs in truth["gear_sets"].items()}
    assert n_racks == len(truth["racks"])
    # Every stored run's samples exist, and no others (no orphan from a rolled-back race).
    stored = {str(p.relative_to(data / "series")) for p in (data / "series").rglob("[!.]*.parquet")}
    assert stored == {run[-1] for run in expected["runs"]}
