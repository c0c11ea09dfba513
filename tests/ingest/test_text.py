"""Shared text helpers: encoding detection, lines, decimal numbers, unit spellings."""

from __future__ import annotations

import math

import pytest

from rackqc.domain.errors import ReadError
from rackqc.pipeline.ingest.text import decode, normalize_unit, parse_decimal, split_lines


@pytest.mark.parametrize(
    "data, text, encoding",
    [
        (b"\xef\xbb\xbfK2142/1 \xc2\xb5m", "K2142/1 µm", "utf-8-sig"),
        (b"K2142/1 \xc2\xb5m", "K2142/1 µm", "utf-8"),
        (b"K2142/1 \xb5m", "K2142/1 µm", "cp1252"),  # not valid UTF-8: falls back
        (b"K2142/1 mm", "K2142/1 mm", "utf-8"),
    ],
)
def test_decode_detects_the_encoding(data, text, encoding):
    assert decode(data, "f.dfq") == (text, encoding)


def test_decode_names_the_line_of_an_undecodable_byte():
    # 0x81 is undefined in Windows-1252; 0xB5 on line 1 rules out UTF-8 first.
    with pytest.raises(ReadError, match=r"f\.dfq: line 3: byte 0x81"):
        decode(b"\xb5m\r\nK0100 1\r\nK1002/1 a\x81b\r\n", "f.dfq")


def test_decode_refuses_utf16():
    with pytest.raises(ReadError, match="UTF-16"):
        decode("K0100 1".encode("utf-16"), "f.dfq")


@pytest.mark.parametrize("text", ["a\r\nb\r\n", "a\nb\n", "a\nb"])
def test_split_lines_numbers_lines_alike_for_crlf_and_lf(text):
    assert split_lines(text) == ["a", "b"]


def test_split_lines_does_not_split_on_control_characters():
    # str.splitlines would split on 0x1C and shift every later line number.
    assert split_lines("a\x1cb\nc") == ["a\x1cb", "c"]


@pytest.mark.parametrize(
    "text, number",
    [("24.050930", 24.05093), ("24,050930", 24.05093), ("-83,888210", -83.88821),
     ("2.49960000000000E+0002", 249.96), (" 7 ", 7.0)],
)
def test_parse_decimal_point_or_comma(text, number):
    assert parse_decimal(text) == number


@pytest.mark.parametrize("text", ["", "  "])
def test_parse_decimal_blank_is_nan(text):
    assert math.isnan(parse_decimal(text))


@pytest.mark.parametrize("text", ["abc", "nan", "inf", "1_000", "1.234,5", "1,2,3", "24.05x"])
def test_parse_decimal_rejects_what_no_machine_writes(text):
    with pytest.raises(ValueError):
        parse_decimal(text)


@pytest.mark.parametrize("unit, spelled", [("\u00b5m", "um"), ("\u03bcm", "um"), (" um ", "um"),
                                           ("°", "deg"), ("mm", "mm")])
def test_normalize_unit_accepts_both_micro_signs(unit, spelled):
    assert normalize_unit(unit) == spelled
