"""Nightly ingestion of the real example files: complete, idempotent, loss-free, order-free."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest
from sqlalchemy import create_engine, select
from sqlalchemy.orm import Session

from rackqc.db import models
from rackqc.db.series import SeriesStore
from rackqc.pipeline.ingest.run import EXIT_QUARANTINED
from rackqc.pipeline.stages import run_ingest

from plantfiles import EXAMPLES
from plantfiles import row_counts as counts_of


def files_below(folder: Path) -> set[str]:
    return {p.name for p in folder.rglob("*") if p.is_file()} if folder.exists() else set()


def test_examples_go_in_completely(inbox, data_dir, db_url):
    summary = run_ingest(inbox, data_dir, db_url)
    assert summary.exit_code == 0, summary.errors
    counts = counts_of(db_url)
    # 1 product, 3 CMM files (a.dfq: 1 rack, b.dfq: 2, CALYPSO: 1 with its hdr companion), 8 bench files.
    assert counts["ingest_log"] == 12
    assert counts["products"] == 1
    assert counts["racks"] == 4 and counts["cmm_reports"] == 4
    assert counts["cmm_values"] == 4 * 174
    assert counts["gear_sets"] == 4 and counts["bench_runs"] == 8
    assert files_below(inbox) == set()
    assert files_below(data_dir / "archive") == {p.name for p in EXAMPLES}


def test_bench_samples_land_in_parquet_in_canonical_units(inbox, data_dir, db_url):
    run_ingest(inbox, data_dir, db_url)
    engine = create_engine(db_url)
    with Session(engine) as s:
        runs = {(r.gear_set_serial, r.test): r for r in s.scalars(select(models.BenchRun))}
    engine.dispose()
    series = SeriesStore(data_dir / "series")
    # GS26-00004 logs yoke in mm and force in kN; the store holds µm and N.
    raw = pd.read_csv(EXAMPLES[0].parents[1] / "bench" / "GS26-00004_rack_drive.csv", comment="#")
    stored = series.read_run(runs[("GS26-00004", "rack_drive")].series_path)
    assert stored["yoke_position"].iloc[0] == pytest.approx(raw["yoke_position [mm]"].iloc[0] * 1000)
    assert stored["rack_force"].iloc[0] == pytest.approx(raw["rack_force [kN]"].iloc[0] * 1000)
    assert runs[("GS26-00004", "rack_drive")].rack_force_max_N == pytest.approx(
        raw["rack_force [kN]"].abs().max() * 1000)
    assert len(series.read_gear_set("GS26-00001")) == sum(
        r.n_samples for (gs, _), r in runs.items() if gs == "GS26-00001")


def test_second_run_changes_nothing(inbox, data_dir, db_url, tmp_path):
    run_ingest(inbox, data_dir, db_url)
    before = counts_of(db_url)
    # The plant re-sends the same files: recognised by content, skipped, archived.
    again = tmp_path / "again"
    for path in EXAMPLES:
        (again / path.parent.name).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, again / path.parent.name / path.name)
    summary = run_ingest(again, data_dir, db_url)
    assert summary.counts["skipped"] == 12 and summary.exit_code == 0
    assert counts_of(db_url) == before
    assert files_below(again) == set()


def test_order_free_bench_before_its_cmm(inbox, data_dir, db_url, tmp_path):
    later = tmp_path / "later"
    shutil.move(str(inbox / "cmm"), str(later))
    assert run_ingest(inbox, data_dir, db_url).exit_code == 0
    assert counts_of(db_url)["cmm_reports"] == 0 and counts_of(db_url)["bench_runs"] == 8
    assert run_ingest(later, data_dir, db_url).exit_code == 0
    engine = create_engine(db_url)
    with Session(engine) as s:
        paired = s.execute(select(models.GearSet.serial, models.CmmReport.id)
                           .join(models.CmmReport, models.CmmReport.rack_serial == models.GearSet.rack_serial)).all()
    engine.dispose()
    assert len(paired) == 4


def test_retest_and_remeasurement_are_kept(inbox, data_dir, db_url):
    run_ingest(inbox, data_dir, db_url)
    retest = inbox / "bench" / "GS26-00002_rack_drive_retest.csv"
    retest.parent.mkdir(parents=True, exist_ok=True)
    text = (EXAMPLES[0].parents[1] / "bench" / "GS26-00002_rack_drive.csv").read_text()
    retest.write_text(text.replace("2026-11-30T09:07:00", "2026-11-30T11:07:00"))
    remeasure = inbox / "cmm" / "CMM1_20261201_a.dfq"
    raw = (EXAMPLES[0].parents[1] / "cmm" / "CMM1_20261130_a.dfq").read_bytes()
    remeasure.write_bytes(raw.replace(b"30.11.2026/06:00:00", b"01.12.2026/06:00:00"))
    assert run_ingest(inbox, data_dir, db_url).exit_code == 0
    counts = counts_of(db_url)
    assert counts["bench_runs"] == 9 and counts["gear_sets"] == 4
    assert counts["cmm_reports"] == 5 and counts["racks"] == 4


def test_quarantined_file_is_kept_with_its_error(inbox, data_dir, db_url):
    bad = inbox / "bench" / "GS26-00002_rack_drive.csv"
    lines = bad.read_text().splitlines(keepends=True)
    lines[200] = lines[200].replace(",", ",abc,", 1)
    bad.write_text("".join(lines))
    summary = run_ingest(inbox, data_dir, db_url)
    assert summary.exit_code == EXIT_QUARANTINED
    (path, message), = summary.errors
    assert "GS26-00002_rack_drive.csv" in message
    kept = data_dir / "quarantine" / "bench" / "GS26-00002_rack_drive.csv"
    assert kept.read_text() == "".join(lines)
    assert "GS26-00002_rack_drive.csv" in (kept.parent / (kept.name + ".error.txt")).read_text()
    counts = counts_of(db_url)
    assert counts["bench_runs"] == 7
    engine = create_engine(db_url)
    with Session(engine) as s:
        log = s.scalar(select(models.IngestLog).where(models.IngestLog.status == "quarantined"))
    engine.dispose()
    assert log.file_name == "GS26-00002_rack_drive.csv" and "GS26-00002" in log.error


def test_fixed_file_from_quarantine_goes_in(inbox, data_dir, db_url, tmp_path):
    product = inbox / "products" / "RP7-M20.toml"
    held = tmp_path / "RP7-M20.toml"
    shutil.move(str(product), str(held))
    summary = run_ingest(inbox, data_dir, db_url)
    # Without its design file every CMM and bench file is for an unknown product.
    assert summary.counts["quarantined"] == 11
    assert all("RP7-M20" in message and "design file" in message for _, message in summary.errors)
    assert counts_of(db_url)["cmm_values"] == 0
    shutil.move(str(held), str(product))
    for path in (data_dir / "quarantine").rglob("*"):
        if path.is_file() and not path.name.endswith(".error.txt"):
            shutil.move(str(path), str(inbox / path.name))
    assert run_ingest(inbox, data_dir, db_url).exit_code == 0
    assert counts_of(db_url)["bench_runs"] == 8


def test_unknown_file_type_is_quarantined(inbox, data_dir, db_url):
    (inbox / "notes.xlsx").write_bytes(b"PK\x03\x04")
    summary = run_ingest(inbox, data_dir, db_url)
    assert summary.exit_code == EXIT_QUARANTINED
    assert "notes.xlsx" in summary.errors[0][1]
    assert (data_dir / "quarantine" / "notes.xlsx").exists()


def test_waiting_companion_stays_in_inbox(inbox, data_dir, db_url, tmp_path):
    shutil.move(str(inbox / "cmm" / "RP7-M20_RK26-00004_chr.txt"), str(tmp_path / "chr.txt"))
    summary = run_ingest(inbox, data_dir, db_url)
    assert summary.exit_code == 0
    assert files_below(inbox) == {"RP7-M20_RK26-00004_hdr.txt"}
    assert summary.waiting


@pytest.mark.parametrize("header, value, says", [
    ("rack_serial", "RK26-00009", "paired with RK26-00002"),
    ("pinion_serial", "PN26-00001", "already in gear set GS26-00001"),
])
def test_gear_set_paired_differently_is_a_bad_file(inbox, data_dir, db_url, header, value, says):
    run_ingest(inbox, data_dir, db_url)
    before = counts_of(db_url)
    text = (EXAMPLES[0].parents[1] / "bench" / "GS26-00002_pinion_drive.csv").read_text()
    old = next(line for line in text.splitlines() if line.startswith(f"# {header}:"))
    changed = text.replace(old, f"# {header}: {value}").replace("09:09:00", "12:09:00")
    if header == "pinion_serial":
        changed = changed.replace("GS26-00002", "GS26-00099").replace("RK26-00002", "RK26-00099")
    (inbox / "GS26-00002_pinion_drive_b.csv").write_text(changed)
    summary = run_ingest(inbox, data_dir, db_url)
    assert summary.exit_code == EXIT_QUARANTINED
    assert says in summary.errors[0][1] and f"'{header}'" in summary.errors[0][1]
    after = counts_of(db_url)
    assert after.pop("ingest_log") == before.pop("ingest_log") + 1
    assert after == before


def _with_lot(text: str, lot: str | None, start: str) -> str:
    """A bench CSV's text with its pinion lot (None: no such line) and another start time."""
    head = "# pinion_serial:"
    line = next(line for line in text.splitlines() if line.startswith(head))
    return text.replace(line, line + ("" if lot is None else f"\n# pinion_lot: {lot}")).replace("09:09:00", start)


def _lots(db_url: str) -> dict:
    engine = create_engine(db_url)
    with engine.connect() as conn:
        lots = dict(conn.execute(select(models.GearSet.serial, models.GearSet.pinion_lot)).all())
    engine.dispose()
    return lots


def test_the_pinion_lot_is_stored_with_the_gear_set_and_never_contradicted(inbox, data_dir, db_url):
    run_ingest(inbox, data_dir, db_url)
    assert set(_lots(db_url).values()) == {None}                     # the examples name no lot: NULL
    text = (EXAMPLES[0].parents[1] / "bench" / "GS26-00002_pinion_drive.csv").read_text()
    (inbox / "retest_1.csv").write_text(_with_lot(text, "PL26-004", "12:09:00"))
    assert run_ingest(inbox, data_dir, db_url).exit_code == 0
    assert _lots(db_url)["GS26-00002"] == "PL26-004"                 # the first file naming a lot sets it
    (inbox / "retest_2.csv").write_text(_with_lot(text, None, "13:09:00"))
    assert run_ingest(inbox, data_dir, db_url).exit_code == 0
    assert _lots(db_url)["GS26-00002"] == "PL26-004"                 # a file naming none leaves it
    before = counts_of(db_url)
    (inbox / "retest_3.csv").write_text(_with_lot(text, "PL26-005", "14:09:00"))
    summary = run_ingest(inbox, data_dir, db_url)
    assert summary.exit_code == EXIT_QUARANTINED
    assert "'pinion_lot'" in summary.errors[0][1] and "is of lot PL26-004, this file says PL26-005" in summary.errors[0][1]
    after = counts_of(db_url)
    assert after.pop("ingest_log") == before.pop("ingest_log") + 1 and after == before
    assert _lots(db_url)["GS26-00002"] == "PL26-004"


def test_a_bad_bench_file_in_a_batch_is_quarantined_whole_and_the_others_go_in(tmp_path, db_url):
    """The bench files of a batch share one transaction: the one that contradicts a gear set the same
    batch pairs (its pinion is another gear set's) is left out whole, every other file goes in."""
    from rackqc.pipeline.ingest.run import BATCH
    from rackqc.sample_data.plant import generate_plant

    truth = generate_plant(tmp_path / "plant", 4, 8)
    inbox = tmp_path / "plant" / "inbox"
    bad = next(r["file"] for r in truth["gear_sets"]["GS26-00003"]["runs"] if r["file"].endswith(".csv"))
    text = (inbox / bad).read_text(encoding="utf-8")
    (inbox / bad).write_text(text.replace("# pinion_serial: PN26-00003", "# pinion_serial: PN26-00001"),
                             encoding="utf-8")
    n_bench = sum(len(g["runs"]) for g in truth["gear_sets"].values())
    assert n_bench <= BATCH                                       # one batch: the case under test

    summary = run_ingest(inbox, tmp_path / "data", db_url)

    assert summary.exit_code == EXIT_QUARANTINED and len(summary.errors) == 1
    assert summary.errors[0][0].endswith(Path(bad).name) and "PN26-00001" in summary.errors[0][1]
    counts = counts_of(db_url)
    assert counts["bench_runs"] == n_bench - 1 and counts["gear_sets"] == 4
    assert (tmp_path / "data" / "quarantine").exists() and files_below(inbox) == set()
    engine = create_engine(db_url)
    with engine.connect() as conn:
        pinions = dict(conn.execute(select(models.GearSet.serial, models.GearSet.pinion_serial)).all())
        logs = conn.execute(select(models.IngestLog.file_name, models.IngestLog.status)).all()
    engine.dispose()
    assert pinions == {f"GS26-0000{i}": f"PN26-0000{i}" for i in range(1, 5)}
    assert sorted(s for name, s in logs if name == Path(bad).name) == ["quarantined"]
    series = SeriesStore(tmp_path / "data" / "series")           # the refused file's samples are removed
    stored = {str(p.relative_to(series.root)) for p in series.root.rglob("*.parquet")}
    assert len(stored) == n_bench - 1


def test_the_same_bench_file_twice_in_one_batch_goes_in_once(inbox, data_dir, db_url):
    """Two names, one content, one batch: the batch's shared transaction fails on the content's unique
    hash and the files take one transaction each, so the first goes in and the second is skipped."""
    bench = EXAMPLES[0].parents[1] / "bench"
    shutil.copy(bench / "GS26-00002_pinion_drive.csv", inbox / "GS26-00002_pinion_drive_copy.csv")
    summary = run_ingest(inbox, data_dir, db_url)
    assert summary.exit_code == 0, summary.errors
    assert summary.counts["skipped"] == 1
    counts = counts_of(db_url)
    assert counts["bench_runs"] == 8 and counts["ingest_log"] == 12
    assert files_below(inbox) == set()


def test_the_inbox_is_hashed_a_chunk_at_a_time_as_the_readers_ask_for_files(tmp_path, db_url):
    """The writer hashes the inbox as the workers ask for files (run._unread), not all of it before
    the first is read: a file still being written to after the first files went to the readers is
    seen changed when its turn comes and left for the next run, not hashed with its old bytes."""
    from rackqc.pipeline.ingest import run
    from rackqc.pipeline.ingest.inbox import scan, settled, sha256_of
    from rackqc.pipeline.stages import open_store

    inbox = tmp_path / "inbox"
    inbox.mkdir()
    for i in range(run._HASH_CHUNK + 2):
        (inbox / f"GS26-{i:05}_rack_drive.csv").write_text(f"# gear_set_serial: GS26-{i:05}\n", encoding="utf-8")
    _, engine, sessions, _ = open_store(tmp_path / "data", db_url)
    items, _ = settled(scan(inbox)[0], settle_s=0)
    summary = run.IngestSummary()
    dest = run.Destinations(tmp_path / "data" / "archive", tmp_path / "data" / "quarantine")

    jobs = run._unread(items, inbox, sessions, dest, summary, on_file=None)
    first = next(jobs)
    last = items[-1].path
    with last.open("a", encoding="utf-8") as fh:          # the station still writing the last file
        fh.write("# station: EOL-4\n")
    rest = list(jobs)
    engine.dispose()

    assert first == (items[0], sha256_of(items[0].path))
    assert [item for item, _ in rest] == items[1:-1]               # hashed later, in inbox order
    assert summary.settling == [str(last)] and summary.counts == {}
