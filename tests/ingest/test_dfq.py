"""Q-DAS DFQ reader, on the plant's example files and variants made from them.

``CMM1_20261130_a.dfq``: 1 rack (RK26-00001), compact value line (line 998),
Windows-1252, CRLF, decimal point. ``CMM1_20261130_b.dfq``: 2 racks
(RK26-00002/3), K-field form, UTF-8 with BOM, decimal comma, LF.
``external/testmeasures.dfq``: a foreign Q-DAS file without rack characteristics.
Variants are the real files transformed in ``tmp_path``.
"""

from __future__ import annotations

import gc
import math
import re
from datetime import datetime
from pathlib import Path

import pandas as pd
import pytest

from rackqc.domain.errors import ReadError
from rackqc.domain.records import CMM_COLUMNS, KIND_UNITS
from rackqc.pipeline.ingest.dfq import parse_dfq, read_dfq
from rackqc.pipeline.ingest.keymap import KeyMap

DATA = Path(__file__).resolve().parents[1] / "data"
A = DATA / "cmm" / "CMM1_20261130_a.dfq"
B = DATA / "cmm" / "CMM1_20261130_b.dfq"
EXTERNAL = DATA / "external" / "testmeasures.dfq"
A_VALUE_LINE = 998  # the compact value line; line 999 is "K0014/0 RK26-00001"


# -- building variants of the real files -----------------------------------

def a_lines() -> list[bytes]:
    """a.dfq as byte lines (cp1252, CRLF), line n at index n - 1."""
    return A.read_bytes().split(b"\r\n")[:-1]


def b_lines() -> list[str]:
    """b.dfq as text lines (the BOM dropped), line n at index n - 1."""
    return B.read_text(encoding="utf-8-sig").split("\n")[:-1]


def crlf(lines: list[bytes]) -> bytes:
    return b"".join(line + b"\r\n" for line in lines)


def b_bytes(lines: list[str]) -> bytes:
    return ("\ufeff" + "".join(line + "\n" for line in lines)).encode("utf-8")


def write(tmp_path: Path, data: bytes, name: str = "CMM1_variant.dfq") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def blocks(line: bytes) -> list[list[bytes]]:
    """A compact value line as characteristics x fields."""
    return [block.split(b"\x14") for block in line.split(b"\x0f")]


def unblocks(parts: list[list[bytes]]) -> bytes:
    return b"\x0f".join(b"\x14".join(fields) for fields in parts)


def edit_field(lines: list[bytes], characteristic: int, field: int, new: bytes) -> list[bytes]:
    """a.dfq lines with one field of one characteristic of the value line replaced."""
    parts = blocks(lines[A_VALUE_LINE - 1])
    parts[characteristic - 1][field] = new
    out = list(lines)
    out[A_VALUE_LINE - 1] = unblocks(parts)
    return out


def by_key(report, serial: str) -> pd.DataFrame:
    df = report.values
    return df[df["rack_serial"] == serial].set_index("key")


# -- the example files ---------------------------------------------------------

def test_a_is_one_rack_compact_cp1252_crlf():
    raw = A.read_bytes()
    assert b"\r\n" in raw and b"\xb5m" in raw  # CRLF, µ as the cp1252 byte 0xB5

    doc = parse_dfq(A)
    assert doc.encoding == "cp1252"
    assert doc.n_characteristics == 174
    assert [(p.form, p.line, len(p.values)) for p in doc.parts] == [("compact", 998, 174)]
    assert doc.parts[0].fields == {"K0014": "RK26-00001"}

    report = read_dfq(A)
    df = report.values
    assert list(df.columns) == CMM_COLUMNS
    assert df["rack_serial"].unique().tolist() == ["RK26-00001"]
    assert df["product"].unique().tolist() == ["RP7-M20"]
    assert report.part_description == "Steering rack RP7-M20"
    assert report.source == str(A)
    assert (df["measured_at"] == datetime(2026, 11, 30, 6, 0, 0)).all()
    assert df[["batch", "operator", "machine"]].drop_duplicates().values.tolist() == [["B01", "7", "CMM1"]]
    assert (df["source_line"] == A_VALUE_LINE).all()
    assert (df["attribute"] == 0).all()


def test_b_is_two_racks_kfield_utf8_bom_decimal_comma_lf():
    raw = B.read_bytes()
    assert raw.startswith(b"\xef\xbb\xbf") and b"\r" not in raw and b"K2101/1 -83,888210\n" in raw

    doc = parse_dfq(B)
    assert doc.encoding == "utf-8-sig"
    assert [(p.form, p.line, len(p.values)) for p in doc.parts] == [("k-field", 998, 174), ("k-field", 1694, 174)]

    df = read_dfq(B).values
    assert df["rack_serial"].unique().tolist() == ["RK26-00002", "RK26-00003"]
    times = df.groupby("rack_serial")["measured_at"].unique()
    assert times["RK26-00002"].tolist() == [pd.Timestamp(2026, 11, 30, 6, 7)]
    assert times["RK26-00003"].tolist() == [pd.Timestamp(2026, 11, 30, 6, 14)]
    # K-field form: each value stands on its own K0001 line.
    first = df[df["rack_serial"] == "RK26-00003"]["source_line"]
    assert first.iloc[0] == 1694 and first.iloc[-1] == 2386
    assert df[["batch", "operator", "machine"]].isna().all().all()


@pytest.mark.parametrize(
    "path, serial, key, raw_text, value",
    [
        (A, "RK26-00001", "POS_01", b"-83.888210\x140\x14", -83.888210),
        (A, "RK26-00001", "HELIX_L_01", b"\x0f25.992594\x14", 25.992594),
        (A, "RK26-00001", "PITCH_02", b"\x0f1.479040\x14", 1.479040),
        (A, "RK26-00001", "OVERBALL_02", b"\x0f24.054344\x14", 24.054344),
        (A, "RK26-00001", "OVERBALL_25", b"\x0f24.042096\x14", 24.042096),
        (B, "RK26-00002", "PITCH_02", b"K0001/12 -0,958378\n", -0.958378),
        (B, "RK26-00002", "OVERBALL_25", b"K0001/174 24,048003\n", 24.048003),
        (B, "RK26-00003", "PITCH_02", b"K0001/12 0,408405\n", 0.408405),
        (B, "RK26-00003", "OVERBALL_25", b"K0001/174 24,050104\n", 24.050104),
    ],
)
def test_spot_values_match_the_raw_text(path, serial, key, raw_text, value):
    assert raw_text in path.read_bytes()
    assert by_key(read_dfq(path), serial).loc[key, "value"] == value


@pytest.mark.parametrize("path", [A, B])
def test_every_rack_has_25_spaces_of_each_kind(path):
    df = read_dfq(path).values
    for _, rack in df.groupby("rack_serial"):
        assert len(rack) == 174
        spaces = rack.groupby("kind")["space"].apply(sorted).to_dict()
        assert spaces.pop("PITCH") == list(range(2, 26))  # no pitch from space 0 to 01
        assert spaces == {k: list(range(1, 26)) for k in ("POS", "HELIX_L", "HELIX_R", "PRESS_L", "PRESS_R",
                                                           "OVERBALL")}
        assert (rack["unit"] == rack["kind"].map(KIND_UNITS)).all()
        assert (rack["key"] == rack["kind"] + "_" + rack["space"].map("{:02d}".format)).all()


@pytest.mark.parametrize("path", [A, B])
def test_limits_are_absolute_and_nan_where_the_file_has_none(path):
    report = read_dfq(path)
    rack = by_key(report, report.values["rack_serial"].iloc[0])
    # K2101/13, K2110/13, K2111/13 (OVERBALL_02): 24.050930, 24.020930, 24.080930
    assert rack.loc["OVERBALL_02", ["nominal", "lower_limit", "upper_limit"]].tolist() == [
        24.05093, 24.02093, 24.08093]
    assert rack.loc["HELIX_L_07", ["nominal", "lower_limit", "upper_limit"]].tolist() == [26.0, 25.95, 26.05]
    assert rack.loc["PITCH_02", ["nominal", "lower_limit", "upper_limit"]].tolist() == [0.0, -12.0, 12.0]
    # POS has no K2110/K2111.
    pos = rack[rack["kind"] == "POS"]
    assert pos["lower_limit"].isna().all() and pos["upper_limit"].isna().all()
    assert pos.loc["POS_01", "nominal"] == -83.888210


# -- units -----------------------------------------------------------------------

def test_pitch_in_mm_is_converted_to_um(tmp_path):
    lines = a_lines()
    assert lines[70] == b"K2142/12 \xb5m"  # PITCH_02's unit, line 71
    lines[70] = b"K2142/12 mm"
    rack = by_key(read_dfq(write(tmp_path, crlf(lines))), "RK26-00001")
    assert rack.loc["PITCH_02", "value"] == 1479.040  # 1.479040 mm
    assert rack.loc["PITCH_02", ["nominal", "lower_limit", "upper_limit"]].tolist() == [0.0, -12000.0, 12000.0]
    assert rack.loc["PITCH_02", "unit"] == "um"
    assert rack.loc["PITCH_03", "value"] == by_key(read_dfq(A), "RK26-00001").loc["PITCH_03", "value"]


def test_pos_in_um_is_converted_to_mm(tmp_path):
    lines = a_lines()
    assert lines[6] == b"K2142/1 mm"  # POS_01
    lines[6] = b"K2142/1 um"
    rack = by_key(read_dfq(write(tmp_path, crlf(lines))), "RK26-00001")
    assert rack.loc["POS_01", ["value", "nominal"]].tolist() == pytest.approx([-0.08388821, -0.08388821])


@pytest.mark.parametrize("micro", ["\u00b5", "\u03bc"])  # micro sign, Greek mu
def test_both_micro_signs_read_as_um(tmp_path, micro):
    lines = [line.replace("\u00b5m", f"{micro}m") for line in b_lines()]
    path = write(tmp_path, b_bytes(lines))
    assert f"K2142/12 {micro}m".encode() in path.read_bytes()
    pd.testing.assert_frame_equal(read_dfq(path).values, read_dfq(B).values)


# -- encodings, line ends, decimal separators ------------------------------------

def _to_utf8(data: bytes) -> bytes:
    return data.decode("cp1252").encode("utf-8")


def _decimal_comma(data: bytes) -> bytes:
    lines = data.split(b"\r\n")
    for n, line in enumerate(lines):
        if line.startswith((b"K2101/", b"K2110/", b"K2111/")):
            lines[n] = line.replace(b".", b",")
    parts = blocks(lines[A_VALUE_LINE - 1])
    for fields in parts:
        fields[0] = fields[0].replace(b".", b",")  # the value only: dates keep their dots
    lines[A_VALUE_LINE - 1] = unblocks(parts)
    return b"\r\n".join(lines)


@pytest.mark.parametrize(
    "transform",
    [
        pytest.param(_to_utf8, id="utf8"),
        pytest.param(lambda d: b"\xef\xbb\xbf" + _to_utf8(d), id="utf8-bom"),
        pytest.param(lambda d: d.replace(b"\r\n", b"\n"), id="lf"),
        pytest.param(_decimal_comma, id="decimal-comma"),
        pytest.param(lambda d: _to_utf8(_decimal_comma(d)).replace(b"\r\n", b"\n"), id="all-at-once"),
    ],
)
def test_a_variants_read_the_same(tmp_path, transform):
    path = write(tmp_path, transform(A.read_bytes()))
    variant, original = read_dfq(path), read_dfq(A)
    pd.testing.assert_frame_equal(variant.values, original.values)
    assert variant.part_description == original.part_description


def test_b_with_crlf_and_decimal_point_reads_the_same(tmp_path):
    text = B.read_text(encoding="utf-8-sig")
    text = re.sub(r"^(K0001/\d+|K2101/\d+|K2110/\d+|K2111/\d+) (-?\d+),(\d+)$", r"\1 \2.\3", text, flags=re.M)
    path = write(tmp_path, text.replace("\n", "\r\n").encode("cp1252"))
    assert b",".join([b"24", b"050104"]) not in path.read_bytes()
    pd.testing.assert_frame_equal(read_dfq(path).values, read_dfq(B).values)


# -- one file, many racks --------------------------------------------------------

def test_many_compact_racks_in_one_file(tmp_path):
    lines = a_lines()
    header, value_line = lines[: A_VALUE_LINE - 1], lines[A_VALUE_LINE - 1]
    records = []
    for n in range(40):
        records += [value_line, b"K0014/0 RK26-1%04d" % n]
    df = read_dfq(write(tmp_path, crlf(header + records))).values
    assert df["rack_serial"].nunique() == 40 and len(df) == 40 * 174
    last = df[df["rack_serial"] == "RK26-10039"].reset_index(drop=True)
    one = read_dfq(A).values
    pd.testing.assert_series_equal(last["value"], one["value"])
    assert (last["source_line"] == A_VALUE_LINE + 2 * 39).all()


def test_kfield_rack_without_characteristic_1_still_starts_a_new_rack(tmp_path):
    lines = b_lines()
    assert lines[1693:1697] == ["K0001/1 -83,888210", "K0002/1 0", "K0004/1 30.11.2026/06:14:00",
                                "K0014/1 RK26-00003"]
    del lines[1693:1697]  # RK26-00003 now begins with K0001/2
    doc = parse_dfq(write(tmp_path, b_bytes(lines)))
    assert [(p.line, len(p.values)) for p in doc.parts] == [(998, 174), (1694, 173)]
    assert doc.parts[0].values[2].value == 25.989261  # RK26-00002's, not overwritten


def test_compact_and_kfield_records_in_one_file(tmp_path):
    # a.dfq's compact rack, then b.dfq's two K-field racks (decimal comma) appended.
    records = [line.encode("cp1252") for line in b_lines()[A_VALUE_LINE - 1:]]
    df = read_dfq(write(tmp_path, crlf(a_lines() + records))).values
    assert df["rack_serial"].unique().tolist() == ["RK26-00001", "RK26-00002", "RK26-00003"]
    from_b = df[df["rack_serial"] != "RK26-00001"].reset_index(drop=True)
    b = read_dfq(B).values
    pd.testing.assert_series_equal(from_b["value"], b["value"])
    assert (from_b["source_line"] == b["source_line"] + 2).all()  # a.dfq has 999 lines, b's header 997


# -- K-lines after a value line, trailing fields -----------------------------------

def test_k_lines_after_a_value_line_attach_to_its_values(tmp_path):
    lines = a_lines()
    lines[A_VALUE_LINE:A_VALUE_LINE] = [b"K0008/5 QS-42", b"K0053/0 615 647", b"K0080/3 201217_055454_",
                                        b"K0006/0 B99"]
    path = write(tmp_path, crlf(lines))
    part = parse_dfq(path).parts[0]
    assert part.fields == {"K0053": "615 647", "K0006": "B99", "K0014": "RK26-00001"}
    assert part.values[3].extra == {"K0080": "201217_055454_"}
    assert part.values[5].operator == "QS-42"  # K0008/5 overrides the line's operator
    assert part.values[4].operator == "7"
    # K0006/0 only fills empty batches; the line has B01 everywhere.
    assert {v.batch for v in part.values.values()} == {"B01"}
    rack = by_key(read_dfq(path), "RK26-00001")
    assert rack.loc["PRESS_R_01", "operator"] == "QS-42"
    assert rack.loc["PRESS_L_01", "operator"] == "7"


def test_missing_trailing_fields_are_empty_and_filled_from_k_lines(tmp_path):
    lines = a_lines()
    # Keep value, attribute, date only: trailing fields missing altogether.
    lines[A_VALUE_LINE - 1] = unblocks([fields[:3] for fields in blocks(lines[A_VALUE_LINE - 1])])
    lines.insert(A_VALUE_LINE, b"K0006/0 B99")
    df = read_dfq(write(tmp_path, crlf(lines))).values
    assert (df["batch"] == "B99").all()
    assert df["operator"].isna().all() and df["machine"].isna().all()
    pd.testing.assert_series_equal(df["value"], read_dfq(A).values["value"])


def test_empty_attribute_means_valid_and_empty_value_is_nan(tmp_path):
    lines = edit_field(edit_field(a_lines(), 2, 1, b""), 3, 0, b"")
    lines = edit_field(lines, 3, 1, b"255")
    rack = by_key(read_dfq(write(tmp_path, crlf(lines))), "RK26-00001")
    assert rack.loc["HELIX_L_01", "attribute"] == 0
    assert math.isnan(rack.loc["HELIX_R_01", "value"]) and rack.loc["HELIX_R_01", "attribute"] == 255


# -- attributes are kept: loss-free ----------------------------------------------

def test_invalid_placeholder_deleted_values_are_kept_with_their_attribute(tmp_path):
    lines = edit_field(edit_field(edit_field(a_lines(), 2, 1, b"129"), 3, 1, b"255"), 4, 1, b"256")
    rack = by_key(read_dfq(write(tmp_path, crlf(lines))), "RK26-00001")
    assert len(rack) == 174
    assert rack.loc[["HELIX_L_01", "HELIX_R_01", "PRESS_L_01", "PRESS_R_01"], "attribute"].tolist() == [
        129, 255, 256, 0]
    assert rack.loc["HELIX_L_01", "value"] == 25.992594  # the value stays, flagged


def test_kfield_attribute_is_kept(tmp_path):
    lines = b_lines()
    assert lines[1038] == "K0002/11 0"
    lines[1038] = "K0002/11 129"
    rack = by_key(read_dfq(write(tmp_path, b_bytes(lines))), "RK26-00002")
    assert rack.loc["PRESS_R_02", "attribute"] == 129
    assert rack.loc["PRESS_R_01", "attribute"] == 0


# -- keymap: plant names --------------------------------------------------------------

def test_plant_names_map_through_the_keymap(tmp_path):
    text = A.read_bytes()
    renamed = re.sub(rb"K2002/(\d+) HELIX_L_(\d\d)", lambda m: b"K2002/%s Flankenlinie links %d"
                     % (m[1], int(m[2])), text)
    assert b"K2002/2 Flankenlinie links 1\r\n" in renamed
    path = write(tmp_path, renamed)
    km = KeyMap({r"Flankenlinie links (?P<jj>\d+)": "HELIX_L_{jj:02d}"})
    pd.testing.assert_frame_equal(read_dfq(path, keymap=km).values, read_dfq(A).values)
    # Without the keymap those 25 characteristics are not rack data: left out.
    assert "HELIX_L" not in set(read_dfq(path).values["kind"])


# -- a foreign Q-DAS file ---------------------------------------------------------------

def test_external_file_parses_completely():
    doc = parse_dfq(EXTERNAL)
    assert doc.n_characteristics == 2
    assert doc.get("K1001", 1) == "Teil 123.456.789"
    assert [doc.get("K2002", i) for i in (1, 2)] == ["Diameter", "Diameter before drill"]
    assert doc.get("K2142", 2) == "cm" and doc.get("K8010", 1) == "0 0 0 0 0 0 0 0 0 0 0"
    assert [p.line for p in doc.parts] == [173, 180, 187, 194, 201]
    assert [(p.values[1].value, p.values[2].value) for p in doc.parts] == [
        (249.96, 249.57), (249.83, 249.40), (249.93, 249.49), (249.88, 249.54), (249.78, 249.34)]
    assert {v.attribute for p in doc.parts for v in p.values.values()} == {0}
    assert [p.values[2].measured_at for p in doc.parts] == [
        datetime(2002, 5, 17, 5, 54, 58), datetime(2002, 5, 17, 5, 54, 58), datetime(2002, 5, 17, 15, 38, 8),
        datetime(2002, 5, 17, 15, 38, 8), datetime(2002, 5, 18, 18, 14, 57)]
    assert doc.parts[4].values[1].measured_at == datetime(2002, 5, 18, 18, 14, 43)
    first = doc.parts[0].values[1]
    assert (first.event, first.batch, first.cavity, first.operator, first.machine,
            first.process_parameter, first.gage) == (None, "some comment here", "0", "49", "0", None, "0")
    assert first.extra == {"K0053": "615 647", "K0080": "201217_055454_", "K0081": "1"}
    assert doc.parts[1].values[2].extra == {"K0053": "615 647", "K0080": "201217_055454_", "K0081": "2"}
    assert doc.parts[4].values[2].extra == {"K0080": "201218_181414_", "K0081": "1"}  # no K0053 here
    assert all(v.serial is None for p in doc.parts for v in p.values.values())


def test_external_file_holds_no_rack_characteristics():
    with pytest.raises(ReadError, match="holds no rack characteristics") as info:
        read_dfq(EXTERNAL)
    assert "testmeasures.dfq" in str(info.value) and "'Diameter'" in str(info.value)


def test_external_file_mapped_by_force_fails_on_its_unit():
    # Mapping 'Diameter' to a rack key gets as far as its unit, cm (K2142/1, line 38).
    with pytest.raises(ReadError, match=r"testmeasures\.dfq: line 38, K2142/1: unit 'cm' does not fit"):
        read_dfq(EXTERNAL, keymap=KeyMap({"Diameter": "OVERBALL_01"}))


# -- bad input: ReadError naming file, line and field -----------------------------------

def _truncate(lines):
    out = list(lines)
    out[A_VALUE_LINE - 1] = b"\x0f".join(out[A_VALUE_LINE - 1].split(b"\x0f")[:170])
    return out


def _insert_byte(lines):
    out = list(lines)
    out[2] = out[2] + b" \x81"  # undefined in Windows-1252, on line 3
    return out


def _replace(index: int, new: bytes):
    def transform(lines):
        out = list(lines)
        out[index] = new
        return out
    return transform


@pytest.mark.parametrize(
    "transform, message",
    [
        (_truncate, "line 998: value line has 170 characteristics, K0100 says 174"),
        (lambda ls: edit_field(ls, 7, 0, b"-76.89x526"), "line 998, characteristic 7: value (K0001) is '-76.89x526'"),
        (lambda ls: edit_field(ls, 7, 0, b"nan"), "line 998, characteristic 7: value (K0001)"),
        (lambda ls: edit_field(ls, 2, 1, b"x"), "line 998, characteristic 2: attribute (K0002) is 'x'"),
        (lambda ls: edit_field(ls, 3, 2, b"31.11.2026/06:00:00"),
         "line 998, characteristic 3: measured_at (K0004) is '31.11.2026/06:00:00'"),
        (lambda ls: edit_field(ls, 3, 2, b"2026-11-30 06:00:00"), "line 998, characteristic 3: measured_at"),
        (lambda ls: edit_field(ls, 4, 9, b"CONTURA\x14extra"), "line 998, characteristic 4: 11 fields"),
        (lambda ls: ls[:A_VALUE_LINE], "line 998: value record has no rack serial (K0014)"),
        (lambda ls: ls[1:], "line 997: value record before K0100"),
        (_insert_byte, "line 3: byte 0x81 cannot be decoded as cp1252"),
        (_replace(0, b"K0100 17x"), "line 1: K0100 is '17x'"),
        (_replace(6, b"K2142/1 deg"), "line 7, K2142/1: unit 'deg' does not fit POS"),
        (_replace(73, b"K2101/13 24.05O930"), "line 74, K2101/13: '24.05O930' is not a number"),
        (_replace(38, b"K2002/7 POS_01"), "line 39, K2002/7: characteristic 7 ('POS_01') maps to POS_01, as "
                                          "characteristic 1 does"),
        (_replace(A_VALUE_LINE, b"K0014/0"), "line 998: value record has no rack serial"),
        (_replace(A_VALUE_LINE, b"K0002/175 0"), "line 999, K0002/175: the record has no value of characteristic 175"),
        (_replace(A_VALUE_LINE, b"Kabc/0 RK26-00001"), "line 999: K-field code 'Kabc/0'"),
    ],
)
def test_bad_compact_input_names_file_line_and_field(tmp_path, transform, message):
    path = write(tmp_path, crlf(transform(a_lines())), name="CMM1_bad.dfq")
    with pytest.raises(ReadError) as info:
        read_dfq(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


@pytest.mark.parametrize(
    "index, new, message",
    [
        (1001, "K0001/2 25,98x261", "line 1002, K0001/2: value (K0001) is '25,98x261'"),
        (999, "K0004/1 2026-11-30", "line 1000, K0004/1: measured_at (K0004) is '2026-11-30'"),
        (997, "K0002/1 0", "line 998, K0002/1: value field before any value record"),
        (997, "K0001/175 1,0", "line 998, K0001/175: characteristic index 175 (expected 1..174 (K0100))"),
    ],
)
def test_bad_kfield_input_names_file_line_and_field(tmp_path, index, new, message):
    lines = b_lines()
    lines[index] = new
    path = write(tmp_path, b_bytes(lines), name="CMM1_bad_b.dfq")
    with pytest.raises(ReadError) as info:
        read_dfq(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


def test_kfield_rack_without_serial(tmp_path):
    lines = [line for line in b_lines() if not line.startswith("K0014/")]
    path = write(tmp_path, b_bytes(lines))
    with pytest.raises(ReadError, match=r"CMM1_variant\.dfq: line 998: value record has no rack serial"):
        read_dfq(path)


def test_missing_product_id(tmp_path):
    path = write(tmp_path, crlf([line for line in a_lines() if not line.startswith(b"K1001/")]))
    with pytest.raises(ReadError, match=r"CMM1_variant\.dfq: header: K1001/1 \(product id\) missing"):
        read_dfq(path)


def test_header_only_file_has_no_value_records(tmp_path):
    path = write(tmp_path, crlf(a_lines()[: A_VALUE_LINE - 1]))
    assert parse_dfq(path).parts == []
    with pytest.raises(ReadError, match="no value records"):
        read_dfq(path)


def test_garbage_collector_is_restored_after_a_failed_read(tmp_path):
    path = write(tmp_path, crlf(_truncate(a_lines())))
    assert gc.isenabled()
    with pytest.raises(ReadError):
        read_dfq(path)
    assert gc.isenabled()
