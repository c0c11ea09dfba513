"""rackqc export: measured and predicted channels of one gear set, per bench run, CSV and Parquet."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from rackqc.cli import app
from rackqc.db import models
from rackqc.pipeline.compute import versions_for
from rackqc.read.export import UnknownGearSet, run_export

from computeplant import generated_plant, inbox, store, truth  # noqa: F401 - fixtures

SERIAL = "GS26-00001"
MOTION = ["time [s]", "rack_position [mm]", "direction"]
# The multibody model while it cannot be imported: its columns are absent, not empty.
MODELS = ["analytical"] + ([] if "multibody" in versions_for("all")[1] else ["multibody"])
SOURCES = ["measured", *MODELS]
COLUMNS = {
    "rack_drive": MOTION + [f"{source}_{channel}" for source in SOURCES for channel in
                            ("rack_roll [deg]", "yoke_position [um]", "rack_force [N]")],
    "pinion_drive": MOTION + [f"{source}_pinion_torque [N*m]" for source in SOURCES],
}
STORED = {"rack_roll [deg]": "rack_roll", "yoke_position [um]": "yoke_position", "rack_force [N]": "rack_force",
          "pinion_torque [N*m]": "pinion_torque"}


@pytest.fixture
def computed(inbox, store):
    store.ingest(inbox)
    for model in MODELS:
        store.compute(model, serials=[SERIAL] if model != "analytical" else None)
    return store


def test_export_writes_every_run_in_both_formats_with_the_stored_values(computed, tmp_path):
    out = tmp_path / "export"
    result = CliRunner().invoke(app, ["export", SERIAL, "--out", str(out), "--data", str(computed.data),
                                      "--db", computed.db])
    assert result.exit_code == 0, result.output
    rows = computed.rows()
    runs = computed.scalars(select(models.BenchRun).where(models.BenchRun.gear_set_serial == SERIAL))
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{SERIAL}_{Path(run.series_path).stem}.{ext}"
                                                           for run in runs for ext in ("csv", "parquet"))
    for run in runs:
        stem = Path(run.series_path).stem
        from_csv = pd.read_csv(out / f"{SERIAL}_{stem}.csv")
        from_parquet = pq.read_table(out / f"{SERIAL}_{stem}.parquet").to_pandas()
        stored = {"measured": computed.series.read_run(run.series_path)}
        stored |= {v: computed.series.read_run(rows[(v, stem)]["series_path"]) for v in MODELS}
        for table in (from_csv, from_parquet):
            assert list(table.columns) == COLUMNS[run.test]
            np.testing.assert_array_equal(table["time [s]"], stored["measured"]["time"])
            np.testing.assert_array_equal(table["rack_position [mm]"], stored["measured"]["rack_position"])
            np.testing.assert_array_equal(table["direction"], stored["measured"]["direction"])
            for column in COLUMNS[run.test][len(MOTION):]:
                source, channel = column.split("_", 1)
                np.testing.assert_array_equal(table[column], stored[source][STORED[channel]], err_msg=column)


def test_unknown_serial_is_exit_code_2_naming_it(inbox, store, tmp_path):
    store.ingest(inbox)
    result = CliRunner().invoke(app, ["export", "GS99-12345", "--out", str(tmp_path / "x"),
                                      "--data", str(store.data), "--db", store.db])
    assert result.exit_code == 2
    assert "GS99-12345" in result.output and "not in the store" in result.output
    with pytest.raises(UnknownGearSet):
        run_export("GS99-12345", tmp_path / "x", store.data, store.db)
    assert not (tmp_path / "x").exists()


def test_a_gear_set_without_predictions_exports_its_measurements(inbox, store, tmp_path):
    store.ingest(inbox)
    paths = run_export("GS26-00004", tmp_path / "out", store.data, store.db)
    assert len(paths) == 4
    table = pd.read_csv(next(p for p in paths if "pinion_drive" in p.name and p.suffix == ".csv"))
    assert list(table.columns) == MOTION + ["measured_pinion_torque [N*m]"]
