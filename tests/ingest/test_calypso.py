"""ZEISS CALYPSO reader, on the plant's example (RK26-00004) and variants made from it.

``RP7-M20_RK26-00004_chr.txt``: tab-separated, header row, CRLF, Windows-1252,
trailing tab, a ``unit`` column; tolerances relative to nominal. Its
``_hdr.txt`` gives date, time, operator and machine.
"""

from __future__ import annotations

import math
import os
import shutil
from datetime import datetime
from pathlib import Path

import pandas as pd
import pytest

from rackqc.domain.errors import ReadError
from rackqc.domain.records import CMM_COLUMNS
from rackqc.pipeline.ingest.calypso import read_calypso
from rackqc.pipeline.ingest.keymap import KeyMap

DATA = Path(__file__).resolve().parents[1] / "data"
CHR = DATA / "cmm" / "RP7-M20_RK26-00004_chr.txt"
HDR = DATA / "cmm" / "RP7-M20_RK26-00004_hdr.txt"


def chr_rows() -> list[list[str]]:
    """The chr file as rows of fields; the trailing tab gives a last empty field."""
    return [line.split("\t") for line in CHR.read_bytes().decode("cp1252").split("\r\n")[:-1]]


def write_chr(tmp_path: Path, rows: list[list[str]], hdr: bool = True, encoding: str = "cp1252") -> Path:
    """Write rows as a CALYPSO chr file (CRLF), with the example's hdr beside it or not."""
    path = tmp_path / CHR.name
    path.write_bytes("".join("\t".join(row) + "\r\n" for row in rows).encode(encoding))
    if hdr:
        shutil.copy(HDR, tmp_path / HDR.name)
    return path


def column(rows: list[list[str]], name: str) -> int:
    return rows[0].index(name)


def set_field(rows: list[list[str]], line: int, name: str, value: str) -> list[list[str]]:
    out = [list(row) for row in rows]
    out[line - 1][column(rows, name)] = value
    return out


def by_key(df: pd.DataFrame, serial: str = "RK26-00004") -> pd.DataFrame:
    return df[df["rack_serial"] == serial].set_index("key")


@pytest.fixture(scope="module")
def example() -> pd.DataFrame:
    return read_calypso(CHR).values


# -- the example file --------------------------------------------------------------

def test_example_file_has_the_contract_layout():
    raw = CHR.read_bytes()
    assert raw.endswith(b"\t\r\n") and b"\t\xb5m\t" in raw  # trailing tab, CRLF, µ as byte 0xB5


def test_example_with_hdr(example):
    df = example
    assert list(df.columns) == CMM_COLUMNS
    assert len(df) == 174
    assert df["rack_serial"].unique().tolist() == ["RK26-00004"]
    assert df["product"].unique().tolist() == ["RP7-M20"]
    assert (df["measured_at"] == datetime(2026, 11, 30, 6, 21, 0)).all()  # hdr: 2026-11-30 06:21:00
    assert df["operator"].unique().tolist() == ["QS-07"]  # hdr operid
    assert df["machine"].unique().tolist() == ["610032"]  # hdr dmesn
    assert df["batch"].isna().all()
    assert (df["attribute"] == 0).all()
    assert df["source_line"].tolist() == list(range(2, 176))
    counts = df.groupby("kind").size().to_dict()
    assert counts == {"POS": 25, "HELIX_L": 25, "HELIX_R": 25, "PRESS_L": 25, "PRESS_R": 25, "PITCH": 24,
                      "OVERBALL": 25}


@pytest.mark.parametrize(
    "key, raw_text, expected",
    [
        ("HELIX_L_01", "HELIX_L_01\tWinkel\tangle\t26.0317772\t26.0000000\t0.0500000\t-0.0500000\t",
         (26.0317772, 26.0, 25.95, 26.05)),
        ("PITCH_02", "PITCH_02\tAbstand\tdistance\t-1.4669411\t0.0000000\t12.0000000\t-12.0000000\t",
         (-1.4669411, 0.0, -12.0, 12.0)),
        ("OVERBALL_02", "OVERBALL_02\tAbstand\tdistance\t24.0499255\t24.0509303\t0.0300000\t-0.0300000\t",
         (24.0499255, 24.0509303, 24.0209303, 24.0809303)),
        ("PITCH_25", "PITCH_25\tAbstand\tdistance\t7.1203197\t0.0000000\t12.0000000\t-12.0000000\t",
         (7.1203197, 0.0, -12.0, 12.0)),
    ],
)
def test_spot_values_and_absolute_limits(example, key, raw_text, expected):
    assert raw_text in CHR.read_bytes().decode("cp1252")
    row = by_key(example).loc[key]
    assert row["value"] == expected[0] and row["nominal"] == expected[1]
    assert [row["lower_limit"], row["upper_limit"]] == pytest.approx(expected[2:], abs=1e-12)


def test_empty_tolerance_is_a_nan_limit(example, tmp_path):
    pos = by_key(example).loc["POS_01"]  # uppertol and lowertol empty in the file
    assert pos["value"] == -83.88821 and math.isnan(pos["lower_limit"]) and math.isnan(pos["upper_limit"])
    rows = set_field(chr_rows(), 3, "uppertol", "")  # line 3: HELIX_L_01
    row = by_key(read_calypso(write_chr(tmp_path, rows)).values).loc["HELIX_L_01"]
    assert math.isnan(row["upper_limit"]) and row["lower_limit"] == pytest.approx(25.95)


# -- time and meta data: hdr or mtime ---------------------------------------------------

def test_without_hdr_the_mtime_is_the_measurement_time(tmp_path):
    path = write_chr(tmp_path, chr_rows(), hdr=False)
    stamp = datetime(2026, 12, 1, 7, 30, 5)
    os.utime(path, (stamp.timestamp(), stamp.timestamp()))
    df = read_calypso(path).values
    assert (df["measured_at"] == stamp).all()
    assert df[["batch", "operator", "machine"]].isna().all().all()


def test_hdr_without_time_is_midnight(tmp_path):
    path = write_chr(tmp_path, chr_rows())
    (tmp_path / HDR.name).write_bytes(b"planid\tpartnb\tdate\t\r\nRP7-M20\tRK26-00004\t2026-11-30\t\r\n")
    df = read_calypso(path).values
    assert (df["measured_at"] == datetime(2026, 11, 30)).all() and df["operator"].isna().all()


# -- columns by name, not position ------------------------------------------------------

def test_columns_reordered_read_the_same(tmp_path, example):
    rows = chr_rows()
    width = len(rows[0]) - 1  # the trailing tab's empty field stays last
    order = list(range(width))[::-1]
    assert [rows[0][i] for i in order][:3] == ["unit", "featurePosZ", "featurePosY"]
    shuffled = [[row[i] for i in order] + [""] for row in rows]
    pd.testing.assert_frame_equal(read_calypso(write_chr(tmp_path, shuffled)).values, example)


def test_without_unit_column_the_kind_units_apply(tmp_path, example):
    rows = chr_rows()
    unit = column(rows, "unit")
    without = [row[:unit] + row[unit + 1:] for row in rows]
    assert "unit" not in without[0]
    pd.testing.assert_frame_equal(read_calypso(write_chr(tmp_path, without)).values, example)


def test_unit_column_converts_to_canonical_units(tmp_path, example):
    rows = chr_rows()
    unit = column(rows, "unit")
    for row in rows[1:]:
        if row[2].startswith("PITCH_"):
            assert row[unit] == "\u00b5m"
            row[unit] = "mm" if row[2] == "PITCH_02" else "\u03bcm"  # Greek mu: needs UTF-8
    df = by_key(read_calypso(write_chr(tmp_path, rows, encoding="utf-8")).values)
    assert df.loc["PITCH_02", "value"] == pytest.approx(-1466.9411)
    assert df.loc["PITCH_02", ["lower_limit", "upper_limit"]].tolist() == pytest.approx([-12000.0, 12000.0])
    assert (df.loc["PITCH_02", "unit"], df.loc["PITCH_03", "value"]) == ("um", by_key(example).loc["PITCH_03", "value"])


def test_decimal_comma_and_lf_read_the_same(tmp_path, example):
    rows = chr_rows()
    numeric = [column(rows, c) for c in ("actual", "nominal", "uppertol", "lowertol")]
    for row in rows[1:]:
        for i in numeric:
            row[i] = row[i].replace(".", ",")
    path = write_chr(tmp_path, rows)
    path.write_bytes(path.read_bytes().replace(b"\r\n", b"\n"))
    pd.testing.assert_frame_equal(read_calypso(path).values, example)


def test_several_racks_and_products_in_one_file(tmp_path):
    rows = chr_rows()
    other = [list(row) for row in rows[1:]]
    for row in other:
        row[0], row[1] = "RP7-M21", "RK26-00005"
    df = read_calypso(write_chr(tmp_path, rows + other)).values
    assert df.groupby("rack_serial")["product"].unique().map(list).to_dict() == {
        "RK26-00004": ["RP7-M20"], "RK26-00005": ["RP7-M21"]}
    assert len(df) == 2 * 174
    assert df[df["rack_serial"] == "RK26-00005"]["source_line"].iloc[0] == 176


def test_plant_names_map_through_the_keymap(tmp_path, example):
    rows = chr_rows()
    for row in rows[1:]:
        if row[2].startswith("HELIX_R_"):
            row[2] = f"Flankenlinie rechts {int(row[2][-2:])}"
    path = write_chr(tmp_path, rows)
    km = KeyMap({r"Flankenlinie rechts (?P<jj>\d+)": "HELIX_R_{jj:02d}"})
    pd.testing.assert_frame_equal(read_calypso(path, keymap=km).values, example)
    assert len(read_calypso(path).values) == 174 - 25  # unmapped names are left out


# -- bad input: ReadError naming file, line and column ----------------------------------

def _drop_column(name):
    def transform(rows):
        i = column(rows, name)
        return [row[:i] + row[i + 1:] for row in rows]
    return transform


@pytest.mark.parametrize(
    "transform, message",
    [
        (_drop_column("uppertol"), "line 1 (header row): column 'uppertol' missing"),
        (_drop_column("partnb"), "column 'partnb' missing"),
        (lambda rows: set_field(rows, 5, "actual", "20.0054x20"),
         "line 5, column 'actual': '20.0054x20' is not a number"),
        (lambda rows: set_field(rows, 6, "lowertol", "-0.2.0"), "line 6, column 'lowertol'"),
        (lambda rows: set_field(rows, 7, "unit", "inch"), "line 7, column 'unit': unit 'inch' does not fit OVERBALL"),
        (lambda rows: set_field(rows, 4, "partnb", ""), "line 4, column 'partnb': empty"),
        (lambda rows: rows[:10] + [rows[10][:5]] + rows[11:], "line 11: row has 5 fields"),
        (lambda rows: rows + [rows[1]], "line 176: POS_01 of rack RK26-00004 again"),
        (lambda rows: [rows[0]] + [r[:2] + ["Diameter"] + r[3:] for r in rows[1:]], "holds no rack characteristics"),
    ],
)
def test_bad_input_names_file_line_and_column(tmp_path, transform, message):
    path = write_chr(tmp_path, transform(chr_rows()))
    with pytest.raises(ReadError) as info:
        read_calypso(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


def test_undecodable_byte_names_its_line(tmp_path):
    path = write_chr(tmp_path, chr_rows())
    lines = path.read_bytes().split(b"\r\n")
    lines[2] += b"\x81"
    path.write_bytes(b"\r\n".join(lines))
    with pytest.raises(ReadError, match=r"_chr\.txt: line 3: byte 0x81"):
        read_calypso(path)


@pytest.mark.parametrize(
    "hdr, message",
    [
        (b"planid\tpartnb\tdate\ttime\t\r\nRP7-M20\tRK26-00004\t30.11.2026\t06:21:00\t\r\n",
         "line 2, columns 'date', 'time': date/time '30.11.2026 06:21:00'"),
        (b"planid\tpartnb\ttime\t\r\nRP7-M20\tRK26-00004\t06:21:00\t\r\n", "column 'date' missing"),
        (b"planid\tpartnb\tdate\t\r\n", "1 non-empty lines"),
    ],
)
def test_bad_hdr_names_the_hdr_file(tmp_path, hdr, message):
    path = write_chr(tmp_path, chr_rows())
    (tmp_path / HDR.name).write_bytes(hdr)
    with pytest.raises(ReadError) as info:
        read_calypso(path)
    assert str(info.value).startswith(f"{tmp_path / HDR.name}: ")
    assert message in str(info.value)
