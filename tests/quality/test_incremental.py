"""A rack predicted before the bench, then judged on the bench: only what changed is judged again."""

from __future__ import annotations

import shutil

import pandas as pd
from typer.testing import CliRunner

from rackqc.cli import app
from rackqc.pipeline.quality.judge import NO_RUN
from rackqc.pipeline.stages import run_nightly
from rackqc.sample_data.plant import generate_plant

from qualityplant import QualityStore


def test_the_bench_run_of_a_predicted_rack_rejudges_that_rack_alone(tmp_path, db_url):
    truth = generate_plant(tmp_path / "plant", 3, 2)
    inbox, later = tmp_path / "plant" / "inbox", tmp_path / "later"
    serial = "GS26-00002"
    rack = truth["gear_sets"][serial]["rack_serial"]
    for run in truth["gear_sets"][serial]["runs"]:   # the bench files arrive a night later
        (later / run["file"]).parent.mkdir(parents=True, exist_ok=True)
        shutil.move(inbox / run["file"], later / run["file"])
    store = QualityStore(tmp_path / "data", db_url, truth)

    run_nightly(inbox, store.data, db_url, model="analytical")
    first = store.frame("SELECT * FROM quality_flags WHERE rack_serial = :r", {"r": rack})
    assert first["gear_set_serial"].isna().all()
    assert set(first.loc[first["source"] == "measured", "reason"]) >= {NO_RUN}
    # `rackqc quality --serial` judges only that gear set, and only if its inputs changed.
    store.frame("UPDATE gear_set_quality SET input_hash = 'stale' WHERE gear_set_serial = 'GS26-00001'")
    result = CliRunner().invoke(app, ["quality", "--serial", "GS26-00001", "--data", str(store.data), "--db", db_url])
    assert result.exit_code == 0, result.output
    assert "1 gear sets judged, 0 unchanged" in " ".join(result.output.split())
    others = store.frame("SELECT * FROM quality_flags WHERE rack_serial <> :r ORDER BY id", {"r": rack})

    run_nightly(later, store.data, db_url, model="analytical")
    second = store.frame("SELECT * FROM quality_flags WHERE rack_serial = :r", {"r": rack})
    assert set(second["gear_set_serial"]) == {serial}
    measured = second[second["source"] == "measured"]
    assert measured["bench_run_id"].notna().sum() == 4 and NO_RUN not in set(measured["reason"])
    # The prediction came from the CMM alone: the bench run changes none of its verdicts or values.
    columns = ["check_name", "status", "value", "value_lo", "value_hi", "reason"]
    before = first[first["source"] == "predicted"].sort_values("check_name")[columns].reset_index(drop=True)
    after = second[second["source"] == "predicted"].sort_values("check_name")[columns].reset_index(drop=True)
    pd.testing.assert_frame_equal(after, before)
    # The other gear sets were left alone: same rows, same ids.
    pd.testing.assert_frame_equal(store.frame("SELECT * FROM quality_flags WHERE rack_serial <> :r ORDER BY id",
                                              {"r": rack}), others)
