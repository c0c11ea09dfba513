"""Bench TDMS reader, on the example files and on variants written with npTDMS."""

from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from nptdms import ChannelObject, GroupObject, RootObject, TdmsFile, TdmsWriter

from rackqc.domain.errors import ReadError
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms

BENCH = Path(__file__).parents[1] / "data" / "bench"
EXAMPLE = BENCH / "GS26-00001_rack_drive.tdms"
NAMES = {"Rack position": "rack_position", "Pinion angle": "pinion_angle",
         "Rack roll": "rack_roll", "Yoke position": "yoke_position", "Rack force": "rack_force"}


def example():
    """Root properties and {channel: (data, properties)} of the example, as copies."""
    tdms = TdmsFile.read(EXAMPLE)
    channels = {c.name: (c[:].copy(), dict(c.properties)) for c in tdms["Bench"].channels()}
    return dict(tdms.properties), channels


def write(tmp_path, root, channels, group="Bench", name=EXAMPLE.name):
    path = tmp_path / name
    with TdmsWriter(path) as writer:
        writer.write_segment([RootObject(root), GroupObject(group)]
                             + [ChannelObject(group, c, data, props)
                                for c, (data, props) in channels.items()])
    return path


def read_error(path):
    with pytest.raises(ReadError) as err:
        read_bench_tdms(path)
    text = str(err.value)
    assert path.name in text
    return text


# --- the examples ---------------------------------------------------------------

@pytest.mark.parametrize("number, start", [("00001", "2026-11-30T09:00:00"),
                                           ("00003", "2026-11-30T09:14:00")])
def test_example_header(number, start):
    path = BENCH / f"GS26-{number}_rack_drive.tdms"
    run = read_bench_tdms(path)
    assert run.meta.gear_set_serial == f"GS26-{number}"
    assert run.meta.rack_serial == f"RK26-{number}"
    assert run.meta.pinion_serial == f"PN26-{number}"
    assert (run.meta.product, run.meta.test) == ("RP7-M20", "rack_drive")
    assert (run.meta.station, run.meta.operator) == ("EOL-3", "4711")
    assert run.meta.start_time == datetime.fromisoformat(start)
    assert run.meta.sample_rate_hz == pytest.approx(100.0)
    assert run.source == str(path) and run.extra == {}


def test_columns_and_values():
    run = read_bench_tdms(EXAMPLE)
    assert list(run.data.columns) == ["time", "rack_position", "pinion_angle", "rack_roll",
                                      "yoke_position", "rack_force", "stroke", "direction"]
    _, channels = example()
    for tdms_name, column in NAMES.items():
        if column != "pinion_angle":
            np.testing.assert_array_equal(run.data[column], channels[tdms_name][0])


def test_time_from_waveform_properties():
    time = read_bench_tdms(EXAMPLE).data["time"].to_numpy()
    assert len(time) == 6000
    assert time[0] == 0.0 and time[-1] == pytest.approx(59.99, abs=1e-9)
    np.testing.assert_allclose(np.diff(time), 0.01, rtol=1e-9)


def test_time_honours_start_offset_and_increment(tmp_path):
    root, channels = example()
    for _, props in channels.values():
        props["wf_increment"], props["wf_start_offset"] = 0.02, 2.5
    run = read_bench_tdms(write(tmp_path, root, channels))
    time = run.data["time"].to_numpy()
    assert time[0] == 2.5 and time[-1] == pytest.approx(2.5 + 5999 * 0.02)
    assert run.meta.sample_rate_hz == pytest.approx(50.0)


def test_units_converted(tmp_path):
    root, channels = example()
    for name, unit, scale in [("Rack roll", "arcmin", 60), ("Yoke position", "mm", 1e-3),
                              ("Rack force", "kN", 1e-3)]:
        data, props = channels[name]
        channels[name] = (data * scale, props | {"unit_string": unit})
    got = read_bench_tdms(write(tmp_path, root, channels)).data
    expected = read_bench_tdms(EXAMPLE).data
    for column in ("rack_roll", "yoke_position", "rack_force"):
        np.testing.assert_allclose(got[column], expected[column], rtol=1e-12)


def test_pinion_angle_unwrapped():
    _, channels = example()
    raw = channels["Pinion angle"][0]
    assert raw.max() < 360 and np.abs(np.diff(raw)).max() > 350     # single-turn encoder
    data = read_bench_tdms(EXAMPLE).data
    angle = data["pinion_angle"].to_numpy()
    turns = (angle - raw) / 360
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)
    assert angle.max() > 1000
    for _, run in data.groupby("stroke"):
        step = np.diff(run["pinion_angle"]) * run["direction"].iloc[0]
        assert (step > 0).all() and step.max() < 1


def test_strokes():
    data = read_bench_tdms(EXAMPLE).data
    assert data.groupby("stroke")["direction"].unique().tolist() == [[1], [-1]]
    turn = data.index[data["stroke"] == 1][0]
    assert turn == 3000
    assert data["rack_position"][turn - 1] == data["rack_position"].max()


def test_pinion_drive(tmp_path):
    """A pinion_drive TDMS, built from the CSV example: multi-turn angle, one stroke."""
    csv = read_bench_csv(BENCH / "GS26-00002_pinion_drive.csv")
    root = {k: getattr(csv.meta, k) for k in ("gear_set_serial", "rack_serial", "pinion_serial",
                                               "product", "test", "station", "operator")}
    root["start_time"] = csv.meta.start_time.isoformat()
    wf = {"wf_increment": 0.01, "wf_start_offset": 0.0,
          "wf_start_time": np.datetime64(csv.meta.start_time)}
    channels = {"Pinion angle": (csv.data["pinion_angle"].to_numpy(), wf | {"unit_string": "deg"}),
                "Pinion torque": (csv.data["pinion_torque"].to_numpy(), wf | {"unit_string": "Nm"}),
                "Rack position": (csv.data["rack_position"].to_numpy(), wf | {"unit_string": "mm"})}
    run = read_bench_tdms(write(tmp_path, root, channels, name="GS26-00002_pinion_drive.tdms"))
    assert run.meta == csv.meta
    for column in ("time", "rack_position", "pinion_angle", "pinion_torque", "stroke", "direction"):
        np.testing.assert_allclose(run.data[column], csv.data[column], rtol=1e-12, atol=1e-12)


# --- broken files ---------------------------------------------------------------

@pytest.mark.parametrize("keep", [0, 10, 27, 28, 1000, 120_000, -8, -1])
def test_truncated_file(tmp_path, keep):
    path = tmp_path / EXAMPLE.name
    path.write_bytes(EXAMPLE.read_bytes()[:keep])
    assert "not a complete TDMS file" in read_error(path)


def test_not_a_tdms_file(tmp_path):
    path = tmp_path / "GS26-00001_rack_drive.tdms"
    path.write_bytes(b"time,rack_position\n" * 10)
    assert "not a complete TDMS file" in read_error(path)


def test_corrupt_metadata(tmp_path):
    raw = bytearray(EXAMPLE.read_bytes())
    raw[4:8] = bytes(4)    # table of contents: no metadata in the only segment
    path = tmp_path / EXAMPLE.name
    path.write_bytes(raw)
    assert "not a complete TDMS file" in read_error(path)


def test_unclosed_segment(tmp_path):
    raw = bytearray(EXAMPLE.read_bytes())
    raw[12:20] = b"\xff" * 8    # what a writer that crashed leaves as next-segment offset
    path = tmp_path / EXAMPLE.name
    path.write_bytes(raw)
    assert "never closed" in read_error(path)


def test_missing_group(tmp_path):
    root, channels = example()
    text = read_error(write(tmp_path, root, channels, group="Data"))
    assert "group 'Bench'" in text and "found: Data" in text


@pytest.mark.parametrize("key", ["rack_serial", "test", "start_time"])
def test_missing_root_property(tmp_path, key):
    root, channels = example()
    del root[key]
    text = read_error(write(tmp_path, root, channels))
    assert "root properties" in text and f"'{key}' is missing" in text


def test_bad_root_properties(tmp_path):
    root, channels = example()
    root["test"] = "yoke_drive"
    assert "root property 'test': unknown test" in read_error(write(tmp_path, root, channels))
    root, channels = example()
    root["start_time"] = "yesterday"
    assert "root property 'start_time'" in read_error(write(tmp_path, root, channels))


def test_pinion_lot_root_property_is_read_and_optional(tmp_path):
    root, channels = example()
    assert read_bench_tdms(write(tmp_path, root, channels)).meta.pinion_lot is None
    root["pinion_lot"] = "PL26-007"
    run = read_bench_tdms(write(tmp_path, root, channels))
    assert run.meta.pinion_lot == "PL26-007" and run.extra == {}


def test_extra_root_property_kept(tmp_path):
    root, channels = example()
    root["fixture"] = "F-12"
    assert read_bench_tdms(write(tmp_path, root, channels)).extra == {"fixture": "F-12"}


def test_missing_channel(tmp_path):
    root, channels = example()
    del channels["Rack roll"]
    text = read_error(write(tmp_path, root, channels))
    assert "group 'Bench': missing channel 'Rack roll'" in text


def test_unknown_channel(tmp_path):
    root, channels = example()
    channels["Temperature"] = channels["Rack roll"]
    assert "channel 'Temperature'" in read_error(write(tmp_path, root, channels))


@pytest.mark.parametrize("prop", ["unit_string", "wf_increment", "wf_start_time",
                                  "wf_start_offset"])
def test_missing_channel_property(tmp_path, prop):
    root, channels = example()
    del channels["Yoke position"][1][prop]
    text = read_error(write(tmp_path, root, channels))
    assert f"channel 'Yoke position': property '{prop}' is missing" in text


def test_channel_length_mismatch(tmp_path):
    root, channels = example()
    data, props = channels["Rack force"]
    channels["Rack force"] = (data[:-1], props)
    text = read_error(write(tmp_path, root, channels))
    assert "channel 'Rack force': 5999 samples" in text and "same length" in text


def test_channel_increment_mismatch(tmp_path):
    root, channels = example()
    channels["Rack roll"][1]["wf_increment"] = 0.001
    text = read_error(write(tmp_path, root, channels))
    assert "channel 'Rack roll', property 'wf_increment'" in text


def test_non_positive_increment(tmp_path):
    root, channels = example()
    for _, props in channels.values():
        props["wf_increment"] = 0.0
    assert "positive sample interval" in read_error(write(tmp_path, root, channels))


def test_yoke_in_newton(tmp_path):
    root, channels = example()
    channels["Yoke position"][1]["unit_string"] = "N"
    text = read_error(write(tmp_path, root, channels))
    assert "channel 'Yoke position'" in text and "length" in text


def test_nan_sample(tmp_path):
    root, channels = example()
    channels["Rack force"][0][1234] = np.nan
    text = read_error(write(tmp_path, root, channels))
    assert "channel 'Rack force', sample 1234" in text and "finite" in text


def test_swapped_samples_break_the_stroke(tmp_path):
    root, channels = example()
    position = channels["Rack position"][0]
    position[[1000, 1001]] = position[[1001, 1000]]
    text = read_error(write(tmp_path, root, channels))
    assert "channel 'Rack position', sample 1001" in text
    assert "monotonic rack position within a stroke" in text


def test_too_short(tmp_path):
    root, channels = example()
    channels = {name: (data[:1], props) for name, (data, props) in channels.items()}
    assert "after 1 sample(s)" in read_error(write(tmp_path, root, channels))


def write_in_two_segments(tmp_path):
    """The example as a logger streams it: the channels written in two segments."""
    root, channels = example()
    path = tmp_path / EXAMPLE.name
    with TdmsWriter(path) as writer:
        for part in (slice(0, 2500), slice(2500, None)):
            writer.write_segment([RootObject(root), GroupObject("Bench")]
                                 + [ChannelObject("Bench", c, data[part], props)
                                    for c, (data, props) in channels.items()])
    return path


def test_several_segments(tmp_path):
    got = read_bench_tdms(write_in_two_segments(tmp_path)).data
    expected = read_bench_tdms(EXAMPLE).data
    assert got.equals(expected)


def test_truncated_in_the_second_segment(tmp_path):
    path = write_in_two_segments(tmp_path)
    path.write_bytes(path.read_bytes()[:-100])
    assert "segment 1 at byte" in read_error(path)


def test_frame_is_writable():
    data = read_bench_tdms(EXAMPLE).data
    data.loc[0, "rack_roll"] = 1.0
    assert data.loc[0, "rack_roll"] == 1.0
