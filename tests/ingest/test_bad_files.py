"""Every bad input of the ingest issue, sent through the nightly ingestion.

Each file must be quarantined whole with an error naming the file, where in it
and what was expected, the rest of the night going in, and the store holding
nothing of the bad file.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rackqc.cli import app
from rackqc.pipeline.ingest.run import EXIT_QUARANTINED
from rackqc.pipeline.stages import run_ingest

from plantfiles import DATA, row_counts


def truncate_tdms(path: Path) -> None:
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])


def drop_csv_column(path: Path, column: str = "rack_roll") -> None:
    lines = path.read_text().splitlines()
    head = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    index = lines[head].split(",").index(next(c for c in lines[head].split(",") if c.startswith(column)))
    rows = [",".join(v for k, v in enumerate(line.split(",")) if k != index) for line in lines[head:]]
    path.write_text("\n".join(lines[:head] + rows) + "\n")


def non_numeric_cell(path: Path) -> None:
    lines = path.read_text().splitlines(keepends=True)
    lines[500] = "0.1,abc," + lines[500].split(",", 2)[2]
    path.write_text("".join(lines))


def short_dfq_value_line(path: Path) -> None:
    raw = path.read_bytes()
    start = raw.index(b"\r\n-83.888210") + 2
    end = raw.index(b"\r\n", start)
    line = raw[start:end]
    path.write_bytes(raw[:start] + line[: line.rindex(b"\x0f")] + raw[end:])


def unknown_product(path: Path) -> None:
    path.write_text(path.read_text().replace("# product: RP7-M20", "# product: RP9-X99"))


def reversed_rows(path: Path) -> None:
    """Swap the rack positions of two samples ten apart; time stays in order."""
    lines = path.read_text().splitlines(keepends=True)
    a, b = lines[1000].split(","), lines[1010].split(",")
    a[1], b[1] = b[1], a[1]
    lines[1000], lines[1010] = ",".join(a), ",".join(b)
    path.write_text("".join(lines))


CASES = {
    # name: (file to spoil, how, what the message must name)
    "truncated TDMS": ("bench/GS26-00001_rack_drive.tdms", truncate_tdms, "TDMS"),
    "missing column": ("bench/GS26-00002_rack_drive.csv", drop_csv_column, "rack_roll"),
    "non-numeric value": ("bench/GS26-00002_rack_drive.csv", non_numeric_cell, "line 501"),
    "short DFQ value line": ("cmm/CMM1_20261130_a.dfq", short_dfq_value_line, "K0100"),
    "unknown product": ("bench/GS26-00004_rack_drive.csv", unknown_product, "RP9-X99"),
    "non-monotonic rack position": ("bench/GS26-00004_rack_drive.csv", reversed_rows, "monotonic"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_file_is_quarantined_whole_and_named(case, inbox, data_dir, db_url):
    relative, spoil, named = CASES[case]
    spoil(inbox / relative)
    spoiled = (inbox / relative).read_bytes()
    summary = run_ingest(inbox, data_dir, db_url)
    assert summary.exit_code == EXIT_QUARANTINED
    assert len(summary.errors) == 1, summary.errors
    message = summary.errors[0][1]
    assert Path(relative).name in message and named in message, message
    assert (data_dir / "quarantine" / relative).read_bytes() == spoiled
    # Nothing of the bad file is stored; everything else went in.
    counts = row_counts(db_url)
    assert counts["ingest_log"] == 12
    if relative.startswith("bench"):
        assert counts["bench_runs"] == 7 and counts["cmm_values"] == 4 * 174
    else:
        assert counts["bench_runs"] == 8 and counts["cmm_reports"] == 3


def test_cli_exit_status_says_some_were_quarantined(inbox, data_dir, tmp_path):
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    runner = CliRunner()
    ok = runner.invoke(app, ["ingest", str(inbox), "--data", str(data_dir), "--db", url])
    assert ok.exit_code == 0, ok.output
    shutil.copy(DATA / "external" / "testmeasures.dfq", inbox / "testmeasures.dfq")
    bad = runner.invoke(app, ["ingest", str(inbox), "--data", str(data_dir), "--db", url])
    assert bad.exit_code == EXIT_QUARANTINED
    assert "testmeasures.dfq" in bad.output and "no rack characteristics" in bad.output
