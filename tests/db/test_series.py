"""The Parquet series store keeps every sample exactly, and never leaves half a file."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from rackqc.db import series
from rackqc.db.series import SeriesStore, run_key
from rackqc.domain.channels import CHANNEL_UNITS

SHA = "0123456789abcdef" * 4


def bench_frame(n: int = 1000, channels=tuple(CHANNEL_UNITS), seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    frame = pd.DataFrame({c: rng.normal(size=n) * 100 for c in channels})
    frame["time"] = np.arange(n) / 100.0
    # Values a text round-trip or a float32 would change.
    frame.loc[:4, channels[-1]] = [np.nan, -0.0, 5e-324, 1.7976931348623157e308, 0.1 + 0.2]
    half = n // 2
    frame["stroke"] = np.repeat([0, 1], [half, n - half]).astype("int64")
    frame["direction"] = np.repeat([1, -1], [half, n - half]).astype("int64")
    return frame


@pytest.fixture
def store(tmp_path) -> SeriesStore:
    return SeriesStore(tmp_path / "series")


def test_round_trip_keeps_values_dtypes_and_units(store):
    frame = bench_frame()
    path = store.write_run("GS26-00001", run_key("rack_drive", SHA), frame)

    assert path == "gear_set=GS26-00001/rack_drive_0123456789ab.parquet"
    back = store.read_run(path)
    expected = frame.astype({"stroke": "int8", "direction": "int8"})
    pd.testing.assert_frame_equal(back, expected, check_exact=True)
    assert np.signbit(back["pinion_torque"].iloc[1])           # -0.0 stayed negative
    assert list(back.dtypes) == [np.float64] * len(CHANNEL_UNITS) + [np.int8, np.int8]
    assert back.attrs["units"] == CHANNEL_UNITS
    assert store.units(path) == CHANNEL_UNITS
    assert pq.read_table(store.root / path).column("pinion_torque").null_count == 0   # NaN is kept a NaN


def test_units_are_in_the_file_itself(store):
    path = store.write_run("GS1", "rack_drive_x", bench_frame(channels=("time", "rack_position", "yoke_position")))
    schema = pq.read_schema(store.root / path)
    assert schema.field("yoke_position").type == pa.float64()
    assert schema.field("stroke").type == pa.int8()
    assert b"rackqc.units" in schema.metadata
    assert store.units(path) == {"time": "s", "rack_position": "mm", "yoke_position": "um"}


def test_layout_is_hive_partitioned_by_gear_set(store):
    store.write_run("GS1", "rack_drive_a", bench_frame(10))
    store.write_run("GS2", "rack_drive_b", bench_frame(20))
    table = ds.dataset(store.root, format="parquet", partitioning="hive").to_table(filter=ds.field("gear_set") == "GS2")
    assert table.num_rows == 20


def test_a_gear_set_reads_all_its_runs(store):
    rack = bench_frame(100, channels=("time", "rack_position", "rack_force"))
    pinion = bench_frame(50, channels=("time", "pinion_angle", "pinion_torque"), seed=1)
    store.write_run("GS1", "rack_drive_a", rack)
    store.write_run("GS1", "pinion_drive_b", pinion)
    store.write_run("GS2", "rack_drive_c", bench_frame(7))

    got = store.read_gear_set("GS1")

    assert len(got) == 150
    assert got["run_key"].value_counts().to_dict() == {"rack_drive_a": 100, "pinion_drive_b": 50}
    assert list(got.columns) == ["run_key", "time", "rack_position", "pinion_angle", "rack_force",
                                 "pinion_torque", "stroke", "direction"]
    a = got[got["run_key"] == "rack_drive_a"].reset_index(drop=True)
    pd.testing.assert_series_equal(a["rack_force"], rack["rack_force"], check_exact=True)
    assert a["pinion_torque"].isna().all()             # a channel the rack-drive run does not record
    assert got.attrs["units"] == {c: CHANNEL_UNITS[c] for c in
                                  ("time", "rack_position", "rack_force", "pinion_angle", "pinion_torque")}
    assert got["stroke"].dtype == np.int8


def test_a_gear_set_is_read_without_opening_other_gear_sets(store):
    store.write_run("GS1", "rack_drive_a", bench_frame(10))
    other = store.root / store.write_run("GS2", "rack_drive_b", bench_frame(10))
    other.write_bytes(b"not parquet at all")

    assert len(store.read_gear_set("GS1")) == 10
    with pytest.raises(pa.ArrowInvalid):
        store.read_gear_set("GS2")


def test_an_unknown_gear_set_has_no_samples(store):
    got = store.read_gear_set("NEVER-TESTED")
    assert got.empty
    assert list(got.columns) == ["run_key", "time", "stroke", "direction"]


def test_writing_again_replaces_the_orphan_of_a_crashed_attempt(store):
    # A crash between the Parquet write and the database commit leaves a file nobody points to.
    target = store.root / "gear_set=GS1" / "rack_drive_a.parquet"
    target.parent.mkdir(parents=True)
    target.write_bytes(b"PAR1 half a file")

    frame = bench_frame(30)
    path = store.write_run("GS1", "rack_drive_a", frame)
    assert store.root / path == target
    assert len(store.read_run(path)) == 30
    assert _files(store) == ["gear_set=GS1/rack_drive_a.parquet"]


def _files(store: SeriesStore) -> list[str]:
    return sorted(str(p.relative_to(store.root)) for p in store.root.rglob("*") if p.is_file())


def _fail_midway(table, where, **kwargs):
    where.write(b"PAR1" + b"\0" * 1000)   # some bytes are out, then the writer dies
    raise OSError("disk full")


def _disk_full_midway(fd, payload):
    os.write(fd, bytes(payload)[:1000])   # the temp file holds part of the run, then the disk is full
    raise OSError(28, "No space left on device")


@pytest.mark.parametrize("break_it", ["encode", "write", "replace"])
def test_a_failed_write_leaves_no_partial_file(store, monkeypatch, break_it):
    if break_it == "encode":
        monkeypatch.setattr(series.pq, "write_table", _fail_midway)
    elif break_it == "write":
        monkeypatch.setattr(series, "_write_all", _disk_full_midway)
    else:
        def refuse(*_):
            raise OSError("rename failed")
        monkeypatch.setattr(series.os, "replace", refuse)

    with pytest.raises(OSError):
        store.write_run("GS1", "rack_drive_a", bench_frame(10))
    assert _files(store) == []


def test_a_failed_rewrite_keeps_the_earlier_file(store, monkeypatch):
    path = store.write_run("GS1", "rack_drive_a", bench_frame(10))
    monkeypatch.setattr(series.pq, "write_table", _fail_midway)

    with pytest.raises(OSError):
        store.write_run("GS1", "rack_drive_a", bench_frame(99))
    assert _files(store) == [path]
    assert len(store.read_run(path)) == 10


def test_an_arrow_table_is_accepted(store):
    frame = bench_frame(10, channels=("time", "rack_roll"))
    path = store.write_run("GS1", "rack_drive_a", pa.Table.from_pandas(frame, preserve_index=False))
    pd.testing.assert_frame_equal(store.read_run(path), frame.astype({"stroke": "int8", "direction": "int8"}),
                                  check_exact=True)


@pytest.mark.parametrize("change, message", [
    (lambda f: f.rename(columns={"rack_force": "Rack force [kN]"}), "unknown"),
    (lambda f: f.drop(columns="stroke"), "missing"),
    (lambda f: f.assign(stroke=300), "'stroke' is not int8"),
    (lambda f: f.assign(direction=0.5), "'direction' is not int8"),
    (lambda f: f.assign(time="soon"), "'time' is not double"),
    (lambda f: f.assign(stroke=pd.array([None] * 10, dtype="Int64")), "'stroke' has 10 missing"),
])
def test_non_canonical_frames_are_refused(store, change, message):
    with pytest.raises(ValueError, match=message):
        store.write_run("GS1", "rack_drive_a", change(bench_frame(10)))
    assert not store.root.exists() or _files(store) == []


@pytest.mark.parametrize("serial", ["../etc", "a/b", ".hidden", ""])
def test_serials_cannot_escape_the_store(store, serial):
    with pytest.raises(ValueError):
        store.write_run(serial, "rack_drive_a", bench_frame(10))


def test_read_run_stays_inside_the_store(store, tmp_path):
    pq.write_table(series.to_table(bench_frame(10)), tmp_path / "outside.parquet")
    with pytest.raises(ValueError, match="outside"):
        store.read_run("../outside.parquet")


def test_a_write_that_is_not_durable_flushes_only_a_file_it_replaces(store, monkeypatch):
    # A power cut cannot be staged here, so the fsyncs are what is checked: a replaced file may be
    # one a committed row points at (a recomputed prediction), and must never be lost with the rename.
    flushed = []
    fsync = os.fsync
    monkeypatch.setattr(series.os, "fsync", lambda fd: (flushed.append(os.readlink(f"/proc/self/fd/{fd}")), fsync(fd)))

    path = store.write_run("GS1", "rack_drive_a", bench_frame(10), durable=False)
    assert flushed == []                                        # a new file waits for the caller's sync()
    store.write_run("GS1", "rack_drive_a", bench_frame(20), durable=False)
    assert len(flushed) == 1 and Path(flushed[0]).name.startswith(".rack_drive_a.")    # the temp, before its rename
    flushed.clear()
    store.write_run("GS1", "rack_drive_b", bench_frame(10))
    names = [Path(p).name for p in flushed]
    assert len(names) == 2 and names[0].startswith(".rack_drive_b.") and names[1] == "gear_set=GS1"   # durable
    assert len(store.read_run(path)) == 20


def test_exists_looks_up_own_run_paths_and_refuses_others_outside(store, tmp_path):
    # Run paths in the store's layout are only looked up (the writer asks for every bench file);
    # anything else still goes through the resolving check.
    path = store.write_run("GS1", "rack_drive_a", bench_frame(10))
    assert store.exists(path)
    store.remove(path)
    assert not store.exists(path)
    (tmp_path / "outside.parquet").write_bytes(b"PAR1")
    with pytest.raises(ValueError, match="outside"):
        store.exists("../outside.parquet")
    with pytest.raises(ValueError, match="outside"):
        store.exists("gear_set=GS1/../../outside.parquet")


def test_runs_stored_with_snappy_before_read_beside_new_ones(store):
    # Stores written until 2026-12-20 hold snappy files; a gear set's folder may now mix them with
    # LZ4_RAW, byte-stream-split ones, and both must read back bit for bit.
    old_frame, new_frame = bench_frame(40, seed=1), bench_frame(30, seed=2)
    old = store.root / "gear_set=GS1" / "rack_drive_old.parquet"
    old.parent.mkdir(parents=True)
    pq.write_table(series.to_table(old_frame), old, compression="snappy", use_dictionary=False)
    new = store.write_run("GS1", "rack_drive_new", new_frame)
    column = pq.ParquetFile(store.root / new).metadata.row_group(0).column(0)
    assert column.compression == "LZ4" and "BYTE_STREAM_SPLIT" in column.encodings
    as_stored = {"stroke": "int8", "direction": "int8"}
    pd.testing.assert_frame_equal(store.read_run("gear_set=GS1/rack_drive_old.parquet"),
                                  old_frame.astype(as_stored), check_exact=True)
    pd.testing.assert_frame_equal(store.read_run(new), new_frame.astype(as_stored), check_exact=True)
    both = store.read_gear_set("GS1")
    assert len(both) == 70 and set(both["run_key"]) == {"rack_drive_old", "rack_drive_new"}
