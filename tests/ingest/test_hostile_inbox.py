"""Issue 16, a hostile inbox: nothing lost, nothing blocked, nothing read that should not be.

Each test is one numbered item of the issue, on SQLite and PostgreSQL wherever the
store is involved; each failed on the code as the issue found it. The hostile files
are those of ``tests/data/hostile/`` or made here from the plant's examples (links,
FIFOs, long names and half-written files cannot be committed).
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest
from sqlalchemy import create_engine, select
from sqlalchemy.orm import Session
from typer.testing import CliRunner

from rackqc.cli import app
from rackqc.db import models
from rackqc.pipeline.faults import InboxRefused
from rackqc.pipeline.ingest.filing import NAME_MAX
from rackqc.pipeline.ingest.safety import inbox_lock
from rackqc.pipeline.stages import run_ingest

from plantfiles import DATA, EXAMPLES, row_counts

PRODUCT = DATA / "products" / "RP7-M20.toml"
BENCH = sorted((DATA / "bench").glob("*.csv"))
HOSTILE = DATA / "hostile"


def inbox_with(tmp_path: Path, *files: Path) -> Path:
    box = tmp_path / "inbox"
    box.mkdir(exist_ok=True)
    for path in (PRODUCT, *files):
        shutil.copy(path, box / path.name)
    return box


def everything_below(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")} if folder.exists() else set()


def log_rows(db_url: str) -> list:
    engine = create_engine(db_url)
    with Session(engine) as s:
        rows = s.execute(select(models.IngestLog.file_name, models.IngestLog.status, models.IngestLog.error,
                                models.IngestLog.stored_as).order_by(models.IngestLog.id)).all()
    engine.dispose()
    return rows


# --- 1: the store ingests itself ---------------------------------------------------------------

def test_a_data_folder_inside_the_inbox_is_refused_before_anything_is_read(tmp_path, db_url):
    box = inbox_with(tmp_path, BENCH[0])
    before = everything_below(box)
    with pytest.raises(InboxRefused, match="inside the inbox"):
        run_ingest(box, box / "rackqc-data", db_url)
    assert everything_below(box) == before            # no store created there, nothing moved


def test_the_default_data_folder_in_the_inbox_as_working_folder_is_refused(tmp_path, monkeypatch):
    box = inbox_with(tmp_path, BENCH[0])
    monkeypatch.chdir(box)                              # `cd inbox && rackqc ingest .`
    for var in ("RACKQC_DATA", "RACKQC_DB", "RACKQC_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    result = CliRunner().invoke(app, ["ingest", "."])
    assert result.exit_code == 5, result.output
    assert "inside the inbox" in result.output and "Traceback" not in result.output
    assert not (box / "rackqc-data").exists() and (box / BENCH[0].name).exists()


def test_a_data_folder_reached_through_a_symlink_into_the_inbox_is_refused(tmp_path, db_url):
    box = inbox_with(tmp_path, BENCH[0])
    (box / "store").mkdir()
    (tmp_path / "data").symlink_to(box / "store")
    with pytest.raises(InboxRefused, match="inside the inbox"):
        run_ingest(box, tmp_path / "data", db_url)
    assert (box / BENCH[0].name).exists() and list((box / "store").iterdir()) == []


def test_an_existing_store_in_the_inbox_is_never_quarantined(tmp_path):
    """The issue's run: a store filled from outside, then the inbox walked with the store inside it."""
    box = inbox_with(tmp_path, BENCH[0])
    data = box / "rackqc-data"
    run_ingest(box, tmp_path / "elsewhere", None)       # a first night, store outside
    shutil.copytree(tmp_path / "elsewhere", data)
    with pytest.raises(InboxRefused):
        run_ingest(box, data, None)
    assert (data / "rackqc.sqlite").is_file() and not (data / "quarantine").exists()


# --- 2: one file blocks the inbox for good -----------------------------------------------------

def long_name(stem_length: int, ending: str = "_pinion_drive.csv") -> str:
    return "L" * (stem_length - len(ending)) + ending


def test_a_long_name_arriving_again_with_new_content_is_filed_and_blocks_nothing(tmp_path, db_url):
    name = long_name(250)
    box = inbox_with(tmp_path, BENCH[0])
    shutil.move(box / BENCH[0].name, box / name)
    data = tmp_path / "data"
    assert run_ingest(box, data, db_url).exit_code == 0
    shutil.copy(BENCH[1], box / name)                   # the same name, another gear set's run
    shutil.copy(BENCH[2], box / BENCH[2].name)          # and a good file behind it
    summary = run_ingest(box, data, db_url)
    assert summary.exit_code == 0, summary.errors
    assert everything_below(box) == set()
    archived = [p for p in (data / "archive").iterdir() if p.name != PRODUCT.name]
    assert len(archived) == 3 and all(len(p.name.encode()) <= NAME_MAX for p in archived)
    assert all(p.name.endswith(".csv") for p in archived)                   # still read by the same reader
    assert [r.file_name for r in log_rows(db_url)].count(name) == 2          # the full name in the log
    assert row_counts(db_url)["bench_runs"] == 3
    # Shortened the same way every time: a rerun finds the files where the first run put them.
    assert run_ingest(box, data, db_url).exit_code == 0


def test_a_bad_file_with_a_long_name_is_quarantined_with_its_error_file(tmp_path, db_url):
    name = long_name(250)
    box = inbox_with(tmp_path)
    (box / name).write_text("# gear_set_serial: GS\nnot a bench log\n")
    summary = run_ingest(box, tmp_path / "data", db_url)
    assert summary.exit_code == 3
    quarantined = sorted(p.name for p in (tmp_path / "data" / "quarantine").iterdir())
    assert len(quarantined) == 2 and quarantined[1] == quarantined[0] + ".error.txt"
    assert all(len(n.encode()) <= NAME_MAX for n in quarantined)
    assert log_rows(db_url)[-1].file_name == name


# --- 4: symbolic links and special files are not read ------------------------------------------

def test_links_and_fifos_are_quarantined_unread_and_the_archive_holds_no_link(tmp_path, db_url):
    box = inbox_with(tmp_path, BENCH[0])
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.copy(BENCH[1], outside / BENCH[1].name)
    (box / "passwd.csv").symlink_to("/etc/passwd")
    (box / BENCH[1].name).symlink_to(outside / BENCH[1].name)        # a good file, but not the inbox's
    (box / "linked_folder").symlink_to(outside, target_is_directory=True)
    os.mkfifo(box / "pipe.csv")                                        # opened, it would block the night
    summary = run_ingest(box, tmp_path / "data", db_url)
    assert summary.exit_code == 3
    errors = dict(summary.errors)
    assert {Path(f).name for f in errors} == {"passwd.csv", BENCH[1].name, "linked_folder", "pipe.csv"}
    assert all("not read" in message for message in errors.values())
    quarantine = tmp_path / "data" / "quarantine"
    texts = " ".join(p.read_text() for p in quarantine.glob("*.error.txt"))
    assert "root:" not in texts and "root:" not in " ".join(str(r.error) for r in log_rows(db_url))
    assert all(os.path.islink(quarantine / n) for n in ("passwd.csv", BENCH[1].name, "linked_folder"))
    assert not any(p.is_symlink() for p in (tmp_path / "data" / "archive").rglob("*"))
    assert row_counts(db_url)["bench_runs"] == 1                       # only the inbox's own file
    assert (outside / BENCH[1].name).read_bytes() == BENCH[1].read_bytes()


def test_with_symlinks_copy_a_link_s_bytes_are_archived_not_the_link(tmp_path, db_url, monkeypatch):
    box = inbox_with(tmp_path)
    (tmp_path / "outside.csv").write_bytes(BENCH[1].read_bytes())
    (box / BENCH[1].name).symlink_to(tmp_path / "outside.csv")
    (tmp_path / "rackqc.toml").write_text('symlinks = "copy"\n')
    monkeypatch.setenv("RACKQC_CONFIG", str(tmp_path / "rackqc.toml"))
    assert run_ingest(box, tmp_path / "data", db_url).exit_code == 0
    archived = tmp_path / "data" / "archive" / BENCH[1].name
    assert not archived.is_symlink() and archived.read_bytes() == BENCH[1].read_bytes()
    (tmp_path / "outside.csv").write_text("changed")                  # the target changes: the archive does not
    assert archived.read_bytes() == BENCH[1].read_bytes()


# --- 5: a file caught while being written ------------------------------------------------------

def cut_at_a_line_end(source: Path, target: Path, fraction: float = 0.4) -> None:
    raw = source.read_bytes()
    target.write_bytes(raw[: raw.index(b"\n", int(len(raw) * fraction)) + 1])


def test_a_file_still_being_written_waits_for_the_settle_time(tmp_path, db_url):
    box = inbox_with(tmp_path)
    os.utime(box / PRODUCT.name, (time.time() - 60, time.time() - 60))
    cut_at_a_line_end(BENCH[0], box / BENCH[0].name)                   # the bench is writing it now
    data = tmp_path / "data"
    summary = run_ingest(box, data, db_url, settle_s=30)
    assert summary.settling == [str(box / BENCH[0].name)] and summary.exit_code == 0
    assert row_counts(db_url)["bench_runs"] == 0 and (box / BENCH[0].name).exists()
    shutil.copy(BENCH[0], box / BENCH[0].name)                         # the bench finished it
    os.utime(box / BENCH[0].name, (time.time() - 31, time.time() - 31))
    summary = run_ingest(box, data, db_url, settle_s=30)
    assert summary.settling == [] and summary.exit_code == 0
    engine = create_engine(db_url)
    with Session(engine) as s:
        n_samples = s.scalars(select(models.BenchRun.n_samples)).all()
    engine.dispose()
    assert n_samples == [len(BENCH[0].read_text().splitlines()) - 10]   # the whole run, once


def test_the_settle_time_is_configuration(tmp_path, monkeypatch):
    from rackqc.config import DEFAULT_SETTLE_S, Settings

    monkeypatch.delenv("RACKQC_SETTLE_S")
    monkeypatch.chdir(tmp_path)
    assert Settings.load().settle_s == DEFAULT_SETTLE_S > 0
    (tmp_path / "rackqc.toml").write_text("settle_s = 12.5\n")
    assert Settings.load().settle_s == 12.5
    monkeypatch.setenv("RACKQC_SETTLE_S", "0")
    assert Settings.load().settle_s == 0
    (tmp_path / "rackqc.toml").write_text('settle_s = "soon"\n')
    with pytest.raises(ValueError, match="settle_s 'soon'.*expected seconds"):
        monkeypatch.delenv("RACKQC_SETTLE_S")
        Settings.load()


def test_by_default_a_file_just_written_waits(tmp_path, monkeypatch):
    monkeypatch.delenv("RACKQC_SETTLE_S")
    box = inbox_with(tmp_path, BENCH[0])
    summary = run_ingest(box, tmp_path / "data", None)
    assert len(summary.settling) == 2 and summary.counts["ingested"] == 0


# --- 7: one ingester per inbox -----------------------------------------------------------------

def test_a_second_ingester_on_a_held_inbox_stops_with_a_message_and_touches_nothing(tmp_path, db_url):
    box = inbox_with(tmp_path, BENCH[0])
    before = everything_below(box)
    with inbox_lock(box):                               # another ingester is working on it
        with pytest.raises(InboxRefused, match=rf"another rackqc ingester .*pid {os.getpid()}"):
            run_ingest(box, tmp_path / "data", db_url)
        assert everything_below(box) == before | {".rackqc-ingest.lock"}
    assert everything_below(box) == before              # the lock is gone with its holder
    assert run_ingest(box, tmp_path / "data", db_url).exit_code == 0


# --- 3: file contents printed as Rich markup ----------------------------------------------------

@pytest.mark.parametrize("command", ["ingest", "nightly"])
def test_markup_in_a_file_is_printed_as_text_and_the_night_goes_on(tmp_path, command):
    # The whole example plant: quality on a gear set with one bench test of two fails on its own
    # (a TypeError in plan_gear_sets, reported in docs/reliability.md, not this item).
    box = inbox_with(tmp_path, HOSTILE / "markup_header.csv", *EXAMPLES)
    result = CliRunner().invoke(app, [command, str(box), "--data", str(tmp_path / "data")])
    assert result.exit_code == 3, result.output           # a quarantined file, not a crash (exit 1)
    assert "MarkupError" not in result.output and "Traceback" not in result.output
    quarantined = [line for line in result.output.splitlines() if line.startswith("quarantined")]
    assert quarantined == [f"quarantined {box / 'markup_header.csv'}: line 5: unknown test '[/]' "
                           f"(expected rack_drive or pinion_drive)"]          # the brackets kept, as text
    if command == "nightly":                                 # compute and quality still ran that night
        assert "compute: 4 gear sets" in result.output and "quality: 4 CMM reports" in result.output
