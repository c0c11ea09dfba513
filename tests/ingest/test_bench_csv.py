"""Bench CSV reader, on the example files and on broken copies of them."""

import csv
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.errors import ReadError
from rackqc.pipeline.ingest.bench_csv import read_bench_csv

BENCH = Path(__file__).parents[1] / "data" / "bench"
RACK_DEG = BENCH / "GS26-00002_rack_drive.csv"      # roll deg, yoke um, force N
RACK_ARCMIN = BENCH / "GS26-00004_rack_drive.csv"   # roll arcmin, yoke mm, force kN
PINION = BENCH / "GS26-00002_pinion_drive.csv"
HEADER_LINES = 9          # "# key: value" lines; the column row is line 10
FIRST_DATA_LINE = 11

STARTS = {
    "GS26-00001_pinion_drive.csv": "2026-11-30T09:02:00",
    "GS26-00002_rack_drive.csv": "2026-11-30T09:07:00",
    "GS26-00002_pinion_drive.csv": "2026-11-30T09:09:00",
    "GS26-00003_pinion_drive.csv": "2026-11-30T09:16:00",
    "GS26-00004_rack_drive.csv": "2026-11-30T09:21:00",
    "GS26-00004_pinion_drive.csv": "2026-11-30T09:23:00",
}


def raw_columns(path):
    """The file's own numbers by column name (without unit), parsed independently."""
    with open(path, encoding="utf-8") as f:
        rows = [r for r in csv.reader(f) if not r[0].startswith("#")]
    names = [cell.split(" [")[0] for cell in rows[0]]
    data = np.array(rows[1:], dtype=float)
    return dict(zip(names, data.T))


def lines_of(path):
    return path.read_text(encoding="utf-8").splitlines()


def write(tmp_path, lines, name="GS26-00002_rack_drive.csv"):
    out = tmp_path / name
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


def edit_cell(lines, lineno, column, value):
    """Put ``value`` in column index ``column`` of 1-based line ``lineno``."""
    cells = lines[lineno - 1].split(",")
    cells[column] = value
    lines[lineno - 1] = ",".join(cells)
    return lines


def read_error(path):
    with pytest.raises(ReadError) as err:
        read_bench_csv(path)
    text = str(err.value)
    assert path.name in text
    return text


# --- the examples ---------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(STARTS))
def test_example_header(name):
    run = read_bench_csv(BENCH / name)
    number = name[5:10]
    test = name.split("_", 1)[1].removesuffix(".csv")
    assert run.meta.gear_set_serial == f"GS26-{number}"
    assert run.meta.rack_serial == f"RK26-{number}"
    assert run.meta.pinion_serial == f"PN26-{number}"
    assert run.meta.product == "RP7-M20"
    assert run.meta.test == test
    assert run.meta.station == "EOL-3"
    assert run.meta.operator == "4711"
    assert run.meta.start_time == datetime.fromisoformat(STARTS[name])
    assert run.meta.sample_rate_hz == 100.0
    assert run.source == str(BENCH / name)
    assert run.extra == {}


def test_rack_drive_columns_and_dtypes():
    data = read_bench_csv(RACK_DEG).data
    assert list(data.columns) == ["time", "rack_position", "pinion_angle", "rack_roll",
                                  "yoke_position", "rack_force", "stroke", "direction"]
    assert all(data[c].dtype == np.float64 for c in data.columns[:-2])
    assert data["stroke"].dtype == np.int64 and data["direction"].dtype == np.int64
    assert len(data) == 6000


def test_pinion_drive_columns():
    data = read_bench_csv(PINION).data
    assert list(data.columns) == ["time", "rack_position", "pinion_angle", "pinion_torque",
                                  "stroke", "direction"]
    np.testing.assert_array_equal(data["pinion_torque"], raw_columns(PINION)["pinion_torque"])


def test_units_converted_by_known_factors():
    raw = raw_columns(RACK_ARCMIN)
    data = read_bench_csv(RACK_ARCMIN).data
    np.testing.assert_allclose(data["rack_roll"], raw["rack_roll"] / 60, rtol=1e-12)
    np.testing.assert_allclose(data["yoke_position"], raw["yoke_position"] * 1000, rtol=1e-12)
    np.testing.assert_allclose(data["rack_force"], raw["rack_force"] * 1000, rtol=1e-12)
    # first data line: 1.72800 arcmin, 0.00638341 mm, 0.165083 kN
    assert data["rack_roll"][0] == pytest.approx(0.0288)
    assert data["yoke_position"][0] == pytest.approx(6.38341)
    assert data["rack_force"][0] == pytest.approx(165.083)


def test_canonical_file_unchanged_and_magnitudes_agree_across_stations():
    raw = raw_columns(RACK_DEG)
    deg = read_bench_csv(RACK_DEG).data
    arcmin = read_bench_csv(RACK_ARCMIN).data
    for column in ("rack_position", "rack_roll", "yoke_position", "rack_force"):
        np.testing.assert_array_equal(deg[column], raw[column])
    # Same gear design, same bench: after conversion the two files' mean magnitudes agree within a
    # factor (measured: force 1.0001, yoke 1.35, roll 1.06); a conversion missed or applied twice is
    # off by 60 (arcmin) or 1000 (mm, kN). The former rel=1.0 held for any two positive numbers.
    for column, factor in (("rack_force", 1.05), ("yoke_position", 2.0), ("rack_roll", 2.0)):
        a, b = np.abs(deg[column]).mean(), np.abs(arcmin[column]).mean()
        assert max(a, b) / min(a, b) <= factor, (column, a, b)
    assert np.abs(arcmin["rack_force"]).mean() == pytest.approx(165, rel=0.05)
    assert np.abs(arcmin["rack_roll"]).max() < 0.1


@pytest.mark.parametrize("micro", ["\u00b5m", "\u03bcm", "um"])
def test_yoke_in_micrometre_spellings(tmp_path, micro):
    lines = lines_of(RACK_DEG)
    lines[9] = lines[9].replace("yoke_position [um]", f"yoke_position [{micro}]")
    data = read_bench_csv(write(tmp_path, lines)).data
    np.testing.assert_array_equal(data["yoke_position"], raw_columns(RACK_DEG)["yoke_position"])


def test_torque_in_Nm_and_roll_in_mrad(tmp_path):
    lines = lines_of(PINION)
    lines[9] = lines[9].replace("[N*m]", "[Nm]")
    data = read_bench_csv(write(tmp_path, lines, PINION.name)).data
    np.testing.assert_array_equal(data["pinion_torque"], raw_columns(PINION)["pinion_torque"])
    lines = lines_of(RACK_DEG)
    lines[9] = lines[9].replace("rack_roll [deg]", "rack_roll [mrad]")
    data = read_bench_csv(write(tmp_path, lines)).data
    np.testing.assert_allclose(data["rack_roll"],
                               raw_columns(RACK_DEG)["rack_roll"] * 0.18 / np.pi, rtol=1e-12)


def test_bom_crlf_and_trailing_blank_lines_tolerated(tmp_path):
    text = RACK_DEG.read_text(encoding="utf-8")
    out = tmp_path / "bom.csv"
    out.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode() + b"\r\n\r\n")
    run = read_bench_csv(out)
    assert run.meta.gear_set_serial == "GS26-00002"
    expected = read_bench_csv(RACK_DEG).data
    assert run.data.equals(expected)


def test_pinion_lot_is_read_when_the_header_has_it_and_none_when_not(tmp_path):
    assert read_bench_csv(RACK_DEG).meta.pinion_lot is None            # the examples carry none
    lines = lines_of(RACK_DEG)
    lines.insert(3, "# pinion_lot: PL26-007 ")
    run = read_bench_csv(write(tmp_path, lines))
    assert run.meta.pinion_lot == "PL26-007" and run.extra == {}
    lines[3] = "# pinion_lot:"                                          # empty: not recorded, no error
    assert read_bench_csv(write(tmp_path, lines)).meta.pinion_lot is None
    lines[3] = "# pinion_lot: " + "L" * 65
    assert "line 4: pinion_lot 'LLL" in read_error(write(tmp_path, lines))


def test_extra_header_keys_kept(tmp_path):
    lines = lines_of(RACK_DEG)
    lines.insert(3, "# fixture: F-12")
    run = read_bench_csv(write(tmp_path, lines))
    assert run.extra == {"fixture": "F-12"}


def test_pinion_angle_unwrapped_in_rack_drive():
    raw = raw_columns(RACK_DEG)["pinion_angle"]
    assert np.abs(np.diff(raw)).max() > 350    # the encoder wraps: 359.794 -> 0.162 at line 2036
    data = read_bench_csv(RACK_DEG).data
    angle = data["pinion_angle"].to_numpy()
    turns = (angle - raw) / 360
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)
    # lines 2035/2036: 359.794 then 0.162, after three earlier wraps
    assert angle[2035 - FIRST_DATA_LINE] == pytest.approx(1079.794)
    assert angle[2036 - FIRST_DATA_LINE] == pytest.approx(1080.162)
    for _, run in data.groupby("stroke"):
        step = np.diff(run["pinion_angle"]) * run["direction"].iloc[0]
        assert (step > 0).all() and step.max() < 1   # grows with the rack, no jumps


def test_multi_turn_pinion_angle_left_alone():
    raw = raw_columns(PINION)["pinion_angle"]
    assert raw.max() > 1000
    np.testing.assert_array_equal(read_bench_csv(PINION).data["pinion_angle"], raw)


def test_rack_drive_strokes_and_turning_point():
    data = read_bench_csv(RACK_DEG).data
    strokes = data.groupby("stroke")
    assert list(strokes.groups) == [0, 1]
    assert strokes["direction"].unique().tolist() == [[1], [-1]]
    first, second = strokes.get_group(0), strokes.get_group(1)
    assert (first["time"].iloc[0], first["time"].iloc[-1]) == (0.0, 29.99)
    assert second["time"].iloc[0] == 30.0   # the repeated 75.0 mm, drive already pulling
    assert first["rack_position"].iloc[-1] == second["rack_position"].iloc[0] == 75.0
    assert second["rack_force"].iloc[0] < 0 < first["rack_force"].iloc[-1]


def test_pinion_drive_is_one_rising_stroke():
    data = read_bench_csv(PINION).data
    assert (data["stroke"] == 0).all() and (data["direction"] == 1).all()


# --- broken copies --------------------------------------------------------------

@pytest.mark.parametrize("key", ["gear_set_serial", "operator", "start_time", "sample_rate_hz"])
def test_missing_header_key(tmp_path, key):
    lines = [line for line in lines_of(RACK_DEG) if not line.startswith(f"# {key}:")]
    text = read_error(write(tmp_path, lines))
    assert "header block" in text and f"'{key}' is missing" in text


def test_empty_header_value(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[6] = "# operator:"
    assert "line 7: 'operator' is empty" in read_error(write(tmp_path, lines))


def test_unknown_test(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[4] = "# test: yoke_drive"
    text = read_error(write(tmp_path, lines))
    assert "line 5: unknown test 'yoke_drive'" in text and "rack_drive or pinion_drive" in text


def test_bad_start_time(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[7] = "# start_time: 30.11.2026 09:07"
    text = read_error(write(tmp_path, lines))
    assert "line 8:" in text and "ISO 8601" in text


def test_bad_sample_rate(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[8] = "# sample_rate_hz: fast"
    assert "line 9: sample_rate_hz 'fast'" in read_error(write(tmp_path, lines))


def test_header_line_without_key_and_duplicate_key(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[2] = "# pinion serial PN26-00002"
    assert "line 3: header line" in read_error(write(tmp_path, lines))
    lines = lines_of(RACK_DEG)
    lines[2] = "# rack_serial: RK26-00099"
    assert "line 3: key 'rack_serial' again (first on line 2)" in read_error(write(tmp_path, lines))


def test_header_not_utf8(tmp_path):
    out = tmp_path / "latin1.csv"
    out.write_bytes(RACK_DEG.read_bytes().replace(b"# station: EOL-3", b"# station: Pr\xfcfstand"))
    assert "line 6: the text is not UTF-8" in read_error(out)


def test_column_without_unit(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[9] = lines[9].replace("rack_roll [deg]", "rack_roll")
    text = read_error(write(tmp_path, lines))
    assert "line 10, column 4: column name 'rack_roll' has no [unit]" in text


def test_unknown_column(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[9] = lines[9].replace("rack_roll [deg]", "rack_tilt [deg]")
    assert "line 10, column 4: unknown column 'rack_tilt'" in read_error(write(tmp_path, lines))


def test_missing_required_column(tmp_path):
    lines = lines_of(RACK_DEG)
    # delete the rack_roll column (index 3) from the column row and every data row
    lines[9:] = [",".join(c for i, c in enumerate(line.split(",")) if i != 3)
                 for line in lines[9:]]
    text = read_error(write(tmp_path, lines))
    assert "line 10: missing column 'rack_roll'" in text
    assert "rack_drive" in text


def test_pinion_drive_needs_torque(tmp_path):
    lines = lines_of(PINION)
    lines[9:] = [",".join(line.split(",")[:2] + line.split(",")[3:]) for line in lines[9:]]
    assert "missing column 'pinion_torque'" in read_error(write(tmp_path, lines, PINION.name))


def test_yoke_in_newton(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[9] = lines[9].replace("yoke_position [um]", "yoke_position [N]")
    text = read_error(write(tmp_path, lines))
    assert "line 10, column 'yoke_position'" in text and "length" in text


def test_unknown_unit(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[9] = lines[9].replace("rack_force [N]", "rack_force [lbf_x]")
    text = read_error(write(tmp_path, lines))
    assert "line 10, column 'rack_force': unknown unit 'lbf_x'" in text


@pytest.mark.parametrize("lineno, column, value, found", [
    (500, 5, "abc", "'abc' is not a number"),
    (FIRST_DATA_LINE, 0, "", "'' is not a number"),
    (6010, 2, "1,5", "7 field(s)"),
    (3000, 1, "12.5.1", "'12.5.1' is not a number"),
])
def test_bad_cell_located(tmp_path, lineno, column, value, found):
    lines = edit_cell(lines_of(RACK_DEG), lineno, column, value)
    text = read_error(write(tmp_path, lines))
    assert f"line {lineno}" in text and found in text


def test_non_numeric_cell_names_its_column(tmp_path):
    lines = edit_cell(lines_of(RACK_DEG), 500, 5, "abc")
    assert "line 500, column 'rack_force'" in read_error(write(tmp_path, lines))


def test_blank_line_inside_data(tmp_path):
    lines = lines_of(RACK_DEG)
    lines.insert(1000, "")
    assert "line 1001: 1 field(s)" in read_error(write(tmp_path, lines))


@pytest.mark.parametrize("value", ["nan", "NaN", "inf", "-inf"])
def test_non_finite_value(tmp_path, value):
    lines = edit_cell(lines_of(RACK_DEG), 1234, 4, value)
    text = read_error(write(tmp_path, lines))
    assert "line 1234, column 'yoke_position'" in text and "not a finite number" in text


def test_file_without_column_row(tmp_path):
    text = read_error(write(tmp_path, lines_of(RACK_DEG)[:HEADER_LINES]))
    assert "line 9: the file ends before the row of column names" in text


@pytest.mark.parametrize("rows", [0, 1])
def test_too_short(tmp_path, rows):
    lines = lines_of(RACK_DEG)[:FIRST_DATA_LINE - 1 + rows]
    text = read_error(write(tmp_path, lines))
    assert f"line {FIRST_DATA_LINE + rows}: the data end after {rows} sample(s)" in text


def test_rack_drive_without_return_stroke(tmp_path):
    lines = lines_of(RACK_DEG)[:3010]   # up to t = 29.99 s, the far end
    text = read_error(write(tmp_path, lines))
    assert "column 'rack_position'" in text and "1 stroke(s)" in text


def test_swapped_rows_break_time(tmp_path):
    lines = lines_of(RACK_DEG)
    lines[799], lines[800] = lines[800], lines[799]     # lines 800 and 801
    text = read_error(write(tmp_path, lines))
    assert "line 801, column 'time'" in text and "strictly increasing time" in text


def test_swapped_positions_break_the_stroke(tmp_path):
    lines = lines_of(RACK_DEG)
    a, b = lines[799].split(","), lines[800].split(",")
    a[1], b[1] = b[1], a[1]
    lines[799], lines[800] = ",".join(a), ",".join(b)
    text = read_error(write(tmp_path, lines))
    assert "line 801, column 'rack_position'" in text
    assert "monotonic rack position within a stroke" in text


def test_position_glitch_beyond_the_stroke_is_blamed_not_the_turning_point(tmp_path):
    lines = edit_cell(lines_of(RACK_DEG), 4000, 1, "80.0")
    text = read_error(write(tmp_path, lines))
    assert "line 4000, column 'rack_position'" in text and "monotonic" in text


def test_frame_is_writable():
    data = read_bench_csv(PINION).data    # canonical units: columns straight from Arrow
    data.loc[0, "rack_position"] = 1.0
    data["time"] += 1.0
    assert data.loc[0, "rack_position"] == 1.0 and data["time"].iloc[0] == 1.0


def test_huge_values_are_a_corrupt_file_not_a_measurement(tmp_path):
    # 1e308 twice would also overflow every sum and peak-to-peak downstream (rackqc.domain.limits).
    lines = edit_cell(edit_cell(lines_of(RACK_DEG), 100, 5, "1e308"), 101, 5, "1e308")
    with pytest.raises(ReadError, match=r"line 100, column 'rack_force': value 1e\+308 N is beyond ±1e\+09 N"):
        read_bench_csv(write(tmp_path, lines))


def test_values_up_to_the_bench_range_pass_and_beyond_it_are_another_unit(tmp_path):
    # Issue 16, item 6: a value no bench measures means the column's unit is not the one it says.
    lines = edit_cell(lines_of(RACK_DEG), 100, 5, "50000")
    data = read_bench_csv(write(tmp_path, lines)).data
    assert data["rack_force"][100 - FIRST_DATA_LINE] == 50_000
    lines = edit_cell(lines_of(RACK_DEG), 100, 5, "50001")
    with pytest.raises(ReadError, match=r"line 100, column 'rack_force': 50001 N \(declared in N\) is beyond what a "
                                        r"bench measures \(expected \|rack force\| ≤ 50000 N"):
        read_bench_csv(write(tmp_path, lines))
