"""A plant's own characteristic names, mapped by configuration; a generated plant going in whole."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from typer.testing import CliRunner

from rackqc.cli import app
from rackqc.pipeline.stages import run_ingest

from plantfiles import row_counts

GERMAN = {"HELIX_L": "Flankenlinie links", "HELIX_R": "Flankenlinie rechts"}


def rename_characteristics(dfq: Path) -> None:
    """The plant's CMM program calls the helix angles 'Flankenlinie links 7' etc."""
    raw = dfq.read_bytes()
    for kind, name in GERMAN.items():
        raw = re.sub(rf"K2002/(\d+) {kind}_(\d\d)".encode(),
                     lambda m: b"K2002/" + m.group(1) + f" {name} {int(m.group(2))}".encode(), raw)
    dfq.write_bytes(raw)


def test_plant_names_need_the_mapping_from_configuration(inbox, data_dir, tmp_path, monkeypatch):
    rename_characteristics(inbox / "cmm" / "CMM1_20261130_a.dfq")
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    monkeypatch.chdir(tmp_path)
    config = tmp_path / "rackqc.toml"
    config.write_text("[characteristics]\n"
                      + "".join(f"'{name} (?P<jj>\\d+)' = \"{kind}_{{jj:02d}}\"\n" for kind, name in GERMAN.items()))
    summary = run_ingest(inbox, data_dir, url)
    assert summary.exit_code == 0, summary.errors
    assert row_counts(url)["cmm_values"] == 4 * 174


def test_unmapped_plant_names_leave_the_rack_incomplete_not_wrong(inbox, data_dir, tmp_path, monkeypatch):
    rename_characteristics(inbox / "cmm" / "CMM1_20261130_a.dfq")
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    monkeypatch.chdir(tmp_path)
    run_ingest(inbox, data_dir, url)
    # Without the mapping the helix angles are not rack keys: that rack has 50 values fewer.
    assert row_counts(url)["cmm_values"] == 4 * 174 - 50


def test_sample_data_command_writes_a_plant_that_goes_in_whole(tmp_path):
    out = tmp_path / "plant"
    result = CliRunner().invoke(app, ["sample-data", str(out), "--sets", "5", "--seed", "11",
                                      "--hidden", "pinion_runout"])
    assert result.exit_code == 0, result.output
    truth = json.loads((out / "truth.json").read_text())
    assert truth["hidden"] == ["pinion_runout"] and len(truth["gear_sets"]) == 5
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    summary = run_ingest(out / "inbox", tmp_path / "data", url)
    assert summary.exit_code == 0, summary.errors
    counts = row_counts(url)
    assert counts["gear_sets"] == 5
    assert counts["bench_runs"] == sum(len(g["runs"]) for g in truth["gear_sets"].values())
    assert counts["racks"] == len(truth["racks"])


def test_worker_processes_store_exactly_what_one_process_does(tmp_path):
    from rackqc.pipeline.ingest.run import Destinations, ingest_inbox
    from rackqc.pipeline.stages import open_store
    from rackqc.sample_data.plant import generate_plant

    from plantfiles import store_content

    generate_plant(tmp_path / "plant", n_sets=12, seed=3)
    results = {}
    for workers in (1, 2):
        inbox = tmp_path / f"inbox{workers}"
        shutil.copytree(tmp_path / "plant" / "inbox", inbox)
        settings, engine, sessions, series = open_store(tmp_path / f"data{workers}")
        summary = ingest_inbox(inbox, sessions, series, Destinations(settings.archive_dir, settings.quarantine_dir),
                               workers=workers)
        assert summary.exit_code == 0 and summary.counts["ingested"] > 16
        results[workers] = store_content(settings.db_url)
        engine.dispose()
    assert results[1] == results[2]
