"""Change detection names its inputs by content: the same files ingested in another order give other
ids but the same input hashes, in compute and in quality, on SQLite and PostgreSQL alike.

Ids are only the order rows were inserted in (a killed ingest on PostgreSQL skips sequence
numbers); hashes made from them would make a rerun of the same night look changed.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from sqlalchemy import select
from sqlalchemy.orm import aliased

from rackqc.db import models as m
from rackqc.db.engine import make_engine
from rackqc.pipeline.stages import run_nightly

#: Ingested first into the second store, the rest a night later: other CMM files first, other gear sets first.
FIRST_NIGHT = ("products/*", "cmm/CMM4_*", "cmm/RP7-M20_RK26-00004_*", "bench/GS26-0000[456]_*")


@pytest.fixture(scope="module")
def in_order(generated_plant, tmp_path_factory) -> dict:
    """The plant's hashes and ids on SQLite, every file ingested in one night."""
    out = tmp_path_factory.mktemp("in_order")
    inbox = Path(shutil.copytree(generated_plant / "inbox", out / "inbox"))
    url = f"sqlite:///{out / 'rackqc.sqlite'}"
    assert run_nightly(inbox, out / "data", url, model="analytical") == 0
    return stored(url)


def test_other_ids_give_the_same_input_hashes(in_order, generated_plant, tmp_path, db_url):
    inbox = generated_plant / "inbox"
    first, second = tmp_path / "first", tmp_path / "second"
    for pattern in FIRST_NIGHT:
        for path in inbox.glob(pattern):
            (first / path.relative_to(inbox)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, first / path.relative_to(inbox))
    shutil.copytree(inbox, second, ignore=lambda folder, names: [
        n for n in names if (first / Path(folder).relative_to(inbox) / n).is_file()])
    run_nightly(first, tmp_path / "data", db_url, model="analytical")        # runs without a report yet: pending, not an error
    assert run_nightly(second, tmp_path / "data", db_url, model="analytical") == 0

    reordered = stored(db_url)

    for ids in ("bench_run_ids", "cmm_report_ids"):       # the same inputs, other ids
        assert reordered[ids].keys() == in_order[ids].keys()
        assert any(reordered[ids][key] != in_order[ids][key] for key in in_order[ids]), ids
    for hashes in ("predictions", "rack_quality", "gear_set_quality"):
        assert len(in_order[hashes]) >= 6, hashes
        assert reordered[hashes] == in_order[hashes], hashes


def stored(url: str) -> dict:
    """Each row's input hash and each run's and report's id, keyed by content the ids do not enter."""
    BR, CR, IL, P, V = m.BenchRun, m.CmmReport, m.IngestLog, m.Prediction, m.ModelVersion
    report_file = aliased(IL)
    report = (report_file.sha256, CR.rack_serial, CR.measured_at)
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            def rows(query) -> dict:
                return {tuple(row[:-1]): row[-1] for row in conn.execute(query)}

            return {
                "bench_run_ids": rows(select(IL.sha256, BR.id).join(IL, IL.id == BR.ingest_id)),
                "cmm_report_ids": rows(select(*report, CR.id).join(report_file, report_file.id == CR.ingest_id)),
                "predictions": rows(select(V.name, IL.sha256, P.input_hash).join(V, V.id == P.model_version_id)
                                    .join(BR, BR.id == P.bench_run_id).join(IL, IL.id == BR.ingest_id)),
                "rack_quality": rows(select(*report, m.RackQuality.input_hash)
                                     .join(CR, CR.id == m.RackQuality.cmm_report_id)
                                     .join(report_file, report_file.id == CR.ingest_id)),
                "gear_set_quality": rows(select(m.GearSetQuality.rack_serial, m.GearSetQuality.input_hash)),
            }
    finally:
        engine.dispose()
