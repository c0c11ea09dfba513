"""A night whose gear sets have only a pinion-drive run and a CMM report (no rack drive) is judged, not a crash.

The rack-drive bench checks are unknown ("not measured": the run that records their channels is
missing); the pinion-torque check is measured from the pinion-drive run; the gear set's day and
station come from that run.
"""

from __future__ import annotations

from pathlib import Path

from rackqc.pipeline.quality.flags import CHECK_CHANNEL
from rackqc.pipeline.stages import run_ingest, run_quality
from rackqc.sample_data.plant import generate_plant

from qualityplant import QualityStore

#: The checks whose channels only a rack-drive run records.
RACK_DRIVE_CHECKS = {check for check, channel in CHECK_CHANNEL.items() if channel != "pinion_torque"}


def _pinion_drive_only_plant(out: Path, n_sets: int) -> dict:
    truth = generate_plant(out, n_sets, 3)
    for info in truth["gear_sets"].values():
        for run in info["runs"]:
            if run["test"] == "rack_drive":
                (out / "inbox" / run["file"]).unlink()
    return truth


def test_gear_sets_with_only_a_pinion_drive_run_are_judged_on_what_they_have(tmp_path, db_url):
    truth = _pinion_drive_only_plant(tmp_path / "plant", 3)
    store = QualityStore(tmp_path / "data", db_url, truth)
    ingested = run_ingest(tmp_path / "plant" / "inbox", store.data, db_url)
    assert ingested.exit_code == 0, ingested.errors

    summary = run_quality(store.data, db_url)

    assert summary.gear_sets == 3
    judged = store.frame("SELECT * FROM gear_set_quality ORDER BY gear_set_serial")
    assert list(judged["gear_set_serial"]) == sorted(truth["gear_sets"])
    assert judged["rack_drive_run_id"].isna().all() and judged["pinion_drive_run_id"].notna().all()
    assert judged["station"].notna().all() and judged["tested_on"].notna().all()
    flags = store.frame("SELECT * FROM quality_flags WHERE source = 'measured'")
    not_measured = flags[flags["check_name"].isin(RACK_DRIVE_CHECKS)]
    assert len(not_measured) == 3 * len(RACK_DRIVE_CHECKS)
    assert set(not_measured["status"]) == {"unknown"} and (not_measured["reason"].str.len() > 0).all()
    torque = flags[flags["check_name"] == "pinion_torque"]
    assert len(torque) == 3 and set(torque["status"]) <= {"pass", "fail"}
    assert torque["bench_run_id"].notna().all()
    # Judged again, nothing changed: the plan of such gear sets hashes the same inputs the same way.
    assert run_quality(store.data, db_url).unchanged == 3
