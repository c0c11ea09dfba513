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
from rackqc.domain.errors import ReadError
from rackqc.pipeline.faults import InboxRefused
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.ingest.filing import NAME_MAX
from rackqc.pipeline.ingest.safety import inbox_lock
from rackqc.pipeline.stages import run_ingest

from hostilefiles import hostile
from plantfiles import DATA, EXAMPLES, row_counts

PRODUCT = DATA / "products" / "RP7-M20.toml"
BENCH = sorted((DATA / "bench").glob("*.csv"))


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
    box = inbox_with(tmp_path, hostile("markup_header.csv", tmp_path / "corpus"), *EXAMPLES)
    result = CliRunner().invoke(app, [command, str(box), "--data", str(tmp_path / "data")])
    assert result.exit_code == 3, result.output           # a quarantined file, not a crash (exit 1)
    assert "MarkupError" not in result.output and "Traceback" not in result.output
    quarantined = [line for line in result.output.splitlines() if line.startswith("quarantined")]
    assert quarantined == [f"quarantined {box / 'markup_header.csv'}: line 5: unknown test '[/]' "
                           f"(expected rack_drive or pinion_drive)"]          # the brackets kept, as text
    if command == "nightly":                                 # compute and quality still ran that night
        assert "compute: 4 gear sets" in result.output and "quality: 4 CMM reports" in result.output


# --- 6: silently wrong data ---------------------------------------------------------------------

CMM = sorted((DATA / "cmm").iterdir())


@pytest.mark.parametrize("name, expected", [
    ("inch_stroke.csv", "line 10, column 'rack_position': unit 'in' is not in the allow-list"),
    ("furlong_stroke.csv", "unit 'furlong' is not in the allow-list"),
    ("metres_as_mm.csv", "column 'rack_position': the rack travels 0.1499 mm, product RP7-M20's toothed length is 174.8 mm"),
    ("clock_9999.csv", "line 8: time 9999-12-31 23:59:59 is outside the sane window"),
    ("teeth_true.toml", "key 'pinion.teeth': Input should be a valid integer, found True"),
])
def test_wrong_data_is_quarantined_with_what_was_expected(tmp_path, db_url, name, expected):
    box = inbox_with(tmp_path, hostile(name, tmp_path / "corpus"))
    summary = run_ingest(box, tmp_path / "data", db_url)
    (_, message), = summary.errors
    assert expected in message
    assert row_counts(db_url)["bench_runs"] == 0 and row_counts(db_url)["products"] == 1


def test_an_allowed_unit_can_be_added_in_the_configuration(tmp_path, db_url, monkeypatch):
    (tmp_path / "rackqc.toml").write_text('[units]\nmm = ["in"]\n')
    monkeypatch.setenv("RACKQC_CONFIG", str(tmp_path / "rackqc.toml"))
    box = inbox_with(tmp_path, hostile("inch_stroke.csv", tmp_path / "corpus"))
    (_, message), = run_ingest(box, tmp_path / "data", db_url).errors
    # Allowed now, the inch stroke is 1905 mm: beyond any bench (and any rack of the product).
    assert "1905 mm (declared in in) is beyond what a bench measures" in message


def test_an_edited_unit_allow_list_counts_from_the_next_file_on(tmp_path, monkeypatch):
    # The allow-list is parsed once per version of rackqc.toml (bench_common.allowed_units), not
    # once per file: adding a spelling, and taking it away again, must still be seen at once.
    config = tmp_path / "rackqc.toml"
    monkeypatch.setenv("RACKQC_CONFIG", str(config))
    inch = hostile("inch_stroke.csv", tmp_path / "corpus")
    with pytest.raises(ReadError, match="unit 'in' is not in the allow-list"):
        read_bench_csv(inch)
    config.write_text('[units]\nmm = ["in"]\n')
    with pytest.raises(ReadError, match="1905 mm \\(declared in in\\) is beyond what a bench measures"):
        read_bench_csv(inch)
    config.unlink()
    with pytest.raises(ReadError, match="unit 'in' is not in the allow-list"):
        read_bench_csv(inch)


def test_an_unknown_characteristic_is_a_warning_in_the_summary_and_the_log(tmp_path, db_url):
    box = inbox_with(tmp_path, hostile("unknown_key.dfq", tmp_path / "corpus"))
    summary = run_ingest(box, tmp_path / "data", db_url)
    assert summary.exit_code == 0
    warning, = summary.warnings
    assert "line 993, K2002/174: characteristic 'Raumtemperatur' maps to no contract key" in warning
    assert log_rows(db_url)[-1].error is None
    engine = create_engine(db_url)
    with Session(engine) as s:
        assert s.scalar(select(models.IngestLog.warnings).where(models.IngestLog.kind == "dfq")) == warning
    engine.dispose()


def test_a_product_file_with_a_known_id_is_a_new_revision_with_history(tmp_path, db_url):
    box = inbox_with(tmp_path)
    data = tmp_path / "data"
    run_ingest(box, data, db_url)
    shutil.copy(hostile("RP7-M20_revised.toml", tmp_path / "corpus"), box / "RP7-M20.toml")
    summary = run_ingest(box, data, db_url)
    assert summary.exit_code == 0
    warning, = summary.warnings
    assert "product RP7-M20: revision 2 replaces revision 1 (pinion.teeth 7 -> 9)" in warning
    engine = create_engine(db_url)
    with Session(engine) as s:
        current = s.get(models.Product, "RP7-M20")
        history = s.execute(select(models.ProductRevision.revision, models.ProductRevision.design)
                            .order_by(models.ProductRevision.revision)).all()
        assert current.revision == 2 and current.design["pinion"]["teeth"] == 9
        assert [(r, d["pinion"]["teeth"]) for r, d in history] == [(1, 7), (2, 9)]
    engine.dispose()
    # The first design again, in a file of its own (the very same bytes would be skipped as ingested):
    # revision 3, not a return to revision 1.
    (box / "RP7-M20.toml").write_text(PRODUCT.read_text() + "# reverted\n")
    run_ingest(box, data, db_url)
    assert row_counts(db_url)["products"] == 1
    engine = create_engine(db_url)
    with Session(engine) as s:
        assert s.get(models.Product, "RP7-M20").revision == 3
    engine.dispose()


def test_a_gear_set_of_another_product_than_its_rack_is_refused(tmp_path, db_url):
    corpus = tmp_path / "corpus"
    box = inbox_with(tmp_path, hostile("RP9-M20.toml", corpus), *CMM, hostile("wrong_product.csv", corpus))
    summary = run_ingest(box, tmp_path / "data", db_url)
    (path, message), = summary.errors
    assert Path(path).name == "wrong_product.csv"
    assert "gear set GS26-00001 is product RP9-M20, its rack RK26-00001 was measured as product RP7-M20" in message


def test_the_same_measurement_with_other_line_ends_is_a_duplicate(tmp_path, db_url):
    box = inbox_with(tmp_path, CMM[0])
    data = tmp_path / "data"
    run_ingest(box, data, db_url)
    before = row_counts(db_url)
    shutil.copy(hostile("lf_duplicate.dfq", tmp_path / "corpus"), box / "CMM1_20261130_a_resent.dfq")
    summary = run_ingest(box, data, db_url)
    assert summary.exit_code == 0 and "is a duplicate of the report from" in summary.warnings[0]
    after = row_counts(db_url)
    assert after["cmm_reports"] == before["cmm_reports"] and after["cmm_values"] == before["cmm_values"]


def test_a_quarantined_file_that_later_goes_in_keeps_its_quarantine_history(tmp_path, db_url):
    box = inbox_with(tmp_path)
    (box / "RP7-M20.toml").unlink()
    shutil.copy(BENCH[0], box / BENCH[0].name)            # no product file yet: quarantined
    data = tmp_path / "data"
    assert run_ingest(box, data, db_url).exit_code == 3
    shutil.move(data / "quarantine" / BENCH[0].name, box / BENCH[0].name)
    shutil.copy(PRODUCT, box / PRODUCT.name)
    assert run_ingest(box, data, db_url).exit_code == 0
    engine = create_engine(db_url)
    with Session(engine) as s:
        row = s.execute(select(models.IngestLog).where(models.IngestLog.file_name == BENCH[0].name)).scalar_one()
    engine.dispose()
    assert row.status == "ingested" and "quarantined until" in row.warnings and "no design file" in row.warnings


# --- 7: every failure a message naming the file and line -----------------------------------------

def with_serial(serial: str) -> str:
    return BENCH[0].read_text().replace("# gear_set_serial: GS26-00001", f"# gear_set_serial: {serial}", 1)


@pytest.mark.parametrize("name, content, expected", [
    ("serial_path.csv", lambda: with_serial("../../etc"), "line 1: gear_set_serial '../../etc' cannot name a part"),
    ("serial_long.csv", lambda: with_serial("G" * 300), "line 1: gear_set_serial 'GGG"),
    ("deep.toml", lambda: "x = " + "[" * 5000 + "]" * 5000 + "\n", "line 1: arrays or tables nested too deep"),
    ("long_line.csv", lambda: BENCH[0].read_text().replace("\n0.100,", "\n" + "1," * 2_500_000 + "\n0.100,", 1),
     "line 21: 2500001 field(s)"),
])
def test_files_no_reader_foresaw_get_a_message_with_file_and_line(tmp_path, db_url, name, content, expected):
    box = inbox_with(tmp_path)
    (box / name).write_text(content())
    (_, message), = run_ingest(box, tmp_path / "data", db_url).errors
    assert message.startswith(f"{box / name}: {expected}")
    assert "reader failed" not in message and len(message) < 400


def test_an_unreachable_database_is_a_message_not_a_traceback(tmp_path):
    box = inbox_with(tmp_path, BENCH[0])
    result = CliRunner().invoke(app, ["ingest", str(box), "--data", str(tmp_path / "data"),
                                      "--db", "postgresql+psycopg://rackqc:secret@127.0.0.1:1/rackqc"])
    assert result.exit_code == 5, result.output            # a storage fault: stopped, nothing moved
    assert "the database cannot be reached" in result.output and "secret" not in result.output
    assert (box / BENCH[0].name).exists()


def test_reports_and_runs_wait_for_a_product_file_still_arriving(tmp_path, db_url):
    box = inbox_with(tmp_path, BENCH[0])
    old = time.time() - 60
    os.utime(box / BENCH[0].name, (old, old))          # the bench file is complete, the product is not
    summary = run_ingest(box, tmp_path / "data", db_url, settle_s=30)
    assert sorted(Path(p).name for p in summary.settling) == sorted([PRODUCT.name, BENCH[0].name])
    assert summary.errors == [] and (box / BENCH[0].name).exists()
