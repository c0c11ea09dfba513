"""Every writer is the inverse of its reader, and writes what the plant's software writes.

Two kinds of checks: the example files of tests/data are rewritten from their
own contents byte for byte (so separators, encodings, line ends, number
formats and header layouts are those of the plant), and each format variant
round-trips through the real reader in rackqc.pipeline.ingest.
"""

from __future__ import annotations

import math
import os
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from nptdms import TdmsFile

from rackqc.domain.product import parse_product, read_product
from rackqc.domain.records import KIND_UNITS, BenchMeta
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms
from rackqc.pipeline.ingest.calypso import read_calypso
from rackqc.pipeline.ingest.dfq import read_dfq
from rackqc.sample_data.writers import (
    Characteristic,
    RackMeasurement,
    product_toml,
    write_bench_csv,
    write_bench_tdms,
    write_calypso,
    write_dfq,
    write_product,
)
from rackqc.sample_data.writers._bench import from_canonical

DATA = Path(__file__).parents[1] / "data"
CMM = DATA / "cmm"
BENCH = DATA / "bench"


# --- helpers: what a report holds, back as writer input ----------------------------------

def characteristics_of(values, pitch_unit="µm") -> list[Characteristic]:
    """The header of a report from the long table (one rack's rows, file order)."""
    spelled = {"um": pitch_unit}
    out = []
    for row in values.itertuples():
        lower = None if math.isnan(row.lower_limit) else row.lower_limit
        upper = None if math.isnan(row.upper_limit) else row.upper_limit
        out.append(Characteristic(row.key, spelled.get(row.unit, row.unit), row.nominal, lower, upper))
    return out


def racks_of(values, gage=None) -> list[RackMeasurement]:
    racks = []
    for serial, rows in values.groupby("rack_serial", sort=False):
        first = rows.iloc[0]
        racks.append(RackMeasurement(serial, first.measured_at.to_pydatetime(), list(rows.value),
                                     list(rows.attribute), first.batch, first.operator, first.machine, gage))
    return racks


def one_rack(values):
    return values[values.rack_serial == values.rack_serial.iloc[0]]


# --- product ---------------------------------------------------------------------------

def test_product_toml_rewrites_the_example_byte_for_byte(tmp_path):
    example = DATA / "products" / "RP7-M20.toml"
    product = read_product(example)
    assert product_toml(product).encode() == example.read_bytes()
    written = write_product(tmp_path, product)
    assert written.name == "RP7-M20.toml"
    assert parse_product(written.read_text()) == product


# --- DFQ -------------------------------------------------------------------------------

def test_dfq_compact_cp1252_crlf_rewrites_example_a(tmp_path):
    example = CMM / "CMM1_20261130_a.dfq"
    values = read_dfq(example).values
    out = write_dfq(tmp_path / example.name, "RP7-M20", "Steering rack RP7-M20", characteristics_of(one_rack(values)),
                    racks_of(values, gage="CONTURA"), form="compact", encoding="cp1252", newline="\r\n")
    raw = out.read_bytes()
    assert raw == example.read_bytes()
    assert b"K2142/12 \xb5m\r\n" in raw and b"\x0f" in raw and b"\x14" in raw


def test_dfq_kfield_utf8_bom_lf_decimal_comma_rewrites_example_b(tmp_path):
    example = CMM / "CMM1_20261130_b.dfq"
    values = read_dfq(example).values
    out = write_dfq(tmp_path / example.name, "RP7-M20", "Steering rack RP7-M20", characteristics_of(one_rack(values)),
                    racks_of(values), form="kfield", encoding="utf-8-sig", newline="\n", decimal=",")
    assert out.read_bytes() == example.read_bytes()


def _random_report(rng, n_racks=3):
    chars = [Characteristic("POS_01", "mm", -10.0), Characteristic("HELIX_L_01", "°", 26.0, 25.95, 26.05),
             Characteristic("PRESS_R_01", "deg", 20.0, 19.8, 20.2), Characteristic("PITCH_02", "um", 0.0, -12.0, 12.0),
             Characteristic("OVERBALL_02", "mm", 24.05093, 24.02093, 24.08093),
             Characteristic("FORM_L_02", "µm", 0.0, None, 8.0)]
    racks = []
    for k in range(n_racks):
        vals = [c.nominal + rng.normal(0, 0.01 if c.unit != "um" else 3.0) for c in chars]
        attrs = [0] * len(chars)
        if k == 1:
            attrs[2] = 129
        racks.append(RackMeasurement(f"RK-{k:03d}", datetime(2026, 12, 1, 7, 10 * k, 5), vals, attrs,
                                     batch=f"B{k:02d}", operator="QS-1", machine="CMM9", gage="CONTURA"))
    return chars, racks


DFQ_VARIANTS = [
    dict(form="compact", encoding="cp1252", newline="\r\n", decimal="."),
    dict(form="compact", encoding="utf-8", newline="\n", decimal=",", n_fields=3),
    dict(form="compact", encoding="utf-8-sig", newline="\r\n", decimal=".", batch_operator_lines=True),
    dict(form="kfield", encoding="cp1252", newline="\r\n", decimal=","),
    dict(form="kfield", encoding="utf-8", newline="\n", decimal="."),
    dict(form=["kfield", "compact", "kfield"], encoding="utf-8-sig", newline="\n", decimal=","),
]


@pytest.mark.parametrize("variant", DFQ_VARIANTS, ids=lambda v: "-".join(map(str, v.values())))
def test_dfq_variants_round_trip_through_read_dfq(tmp_path, variant):
    chars, racks = _random_report(np.random.default_rng(3))
    path = write_dfq(tmp_path / "r.dfq", "RP7-M20", "Steering rack", chars, racks, **variant)
    raw = path.read_bytes()
    assert raw.startswith(b"\xef\xbb\xbf") == (variant["encoding"] == "utf-8-sig")
    assert (b"\r\n" in raw) == (variant["newline"] == "\r\n")
    if variant["encoding"] == "cp1252":
        assert b"\xb0" in raw and b"\xb5" in raw           # ° and µ as single cp1252 bytes
    got = read_dfq(path).values
    assert list(got.rack_serial.unique()) == [r.serial for r in racks]
    for rack in racks:
        rows = got[got.rack_serial == rack.serial]
        assert list(rows.key) == [c.key for c in chars]
        assert np.allclose(rows.value, rack.values, atol=1e-6, rtol=0)
        assert list(rows.attribute) == list(rack.attributes)
        assert (rows.measured_at == rack.measured_at).all()
    first = got[got.rack_serial == racks[0].serial]
    assert list(first.unit) == ["mm", "deg", "deg", "um", "mm", "um"]
    assert np.allclose(first.lower_limit, [np.nan, 25.95, 19.8, -12.0, 24.02093, np.nan], equal_nan=True)
    assert np.allclose(first.upper_limit, [np.nan, 26.05, 20.2, 12.0, 24.08093, 8.0], equal_nan=True)
    if variant["form"] == "compact" and variant.get("n_fields", 10) == 10:
        assert list(first.batch.unique()) == ["B00"] and list(first.machine.unique()) == ["CMM9"]


def test_dfq_compact_line_keeps_only_the_fields_asked_for(tmp_path):
    chars, racks = _random_report(np.random.default_rng(4), n_racks=1)
    raw = write_dfq(tmp_path / "r.dfq", "P", "D", chars, racks, n_fields=3).read_bytes()
    line = next(l for l in raw.split(b"\r\n") if b"\x0f" in l)
    assert {len(c.split(b"\x14")) for c in line.split(b"\x0f")} == {3}


# --- CALYPSO ---------------------------------------------------------------------------

def test_calypso_rewrites_the_example_chr_and_hdr_byte_for_byte(tmp_path):
    example = CMM / "RP7-M20_RK26-00004_chr.txt"
    values = read_calypso(example).values
    rack = racks_of(values)[0]
    paths = write_calypso(tmp_path / example.name, "RP7-M20", characteristics_of(values), rack,
                          operator_id=rack.operator, machine_serial=rack.machine)
    assert [p.name for p in paths] == [example.name, "RP7-M20_RK26-00004_hdr.txt"]
    # The file was written from unrounded values: its deviation column may differ from
    # actual - nominal of the rounded digits in the last digit; everything else is identical.
    ours, theirs = (_rows(p.read_bytes()) for p in (paths[0], example))
    deviation = ours[0].index(b"deviation")
    assert [r[:deviation] + r[deviation + 1:] for r in ours] == [r[:deviation] + r[deviation + 1:] for r in theirs]
    assert np.allclose([float(r[deviation]) for r in ours[1:]], [float(r[deviation]) for r in theirs[1:]],
                       atol=1.01e-7, rtol=0)
    assert paths[0].read_bytes().count(b"\r\n") == example.read_bytes().count(b"\r\n")
    assert paths[1].read_bytes() == (CMM / "RP7-M20_RK26-00004_hdr.txt").read_bytes()
    header = paths[0].read_bytes().split(b"\r\n")[0]
    assert len(header.split(b"\t")) == 36 and header.endswith(b"unit\t")


def _rows(raw: bytes) -> list[list[bytes]]:
    return [line.split(b"\t") for line in raw.split(b"\r\n") if line]


@pytest.mark.parametrize("unit_column,hdr", [(True, True), (False, True), (True, False), (False, False)])
def test_calypso_variants_round_trip_through_read_calypso(tmp_path, unit_column, hdr):
    chars, racks = _random_report(np.random.default_rng(5), n_racks=1)
    chars = [c for c in chars if c.unit in ("mm", "deg", "µm")]       # CALYPSO spells units this way
    chars[3:3] = [Characteristic("PITCH_02", "µm", 0.0, -12.0, 12.0)]
    rack = RackMeasurement("RK-7", datetime(2026, 12, 2, 14, 3, 9), [c.nominal + 0.0123 for c in chars])
    paths = write_calypso(tmp_path / "RP7-M20_RK-7_chr.txt", "RP7-M20", chars, rack,
                          unit_column=unit_column, hdr=hdr, operator_id="QS-02", machine_serial="610033")
    assert len(paths) == (2 if hdr else 1)
    assert os.path.getmtime(paths[0]) == pytest.approx(datetime(2026, 12, 2, 14, 3, 9).timestamp())
    got = read_calypso(paths[0]).values
    assert list(got.key) == [c.key for c in chars]
    assert np.allclose(got.value, rack.values, atol=1e-7, rtol=0)
    assert np.allclose(got.upper_limit, [np.nan if c.upper is None else c.upper for c in chars], equal_nan=True)
    assert (got.measured_at == rack.measured_at).all()
    assert list(got.unit) == [KIND_UNITS[c.kind] for c in chars]


# --- bench -----------------------------------------------------------------------------

def _meta(test="rack_drive", **kw) -> BenchMeta:
    base = dict(gear_set_serial="GS26-09999", rack_serial="RK26-09999", pinion_serial="PN26-09999",
                product="RP7-M20", test=test, station="EOL-9", operator="0815",
                start_time=datetime(2026, 12, 3, 10, 4, 5))
    return BenchMeta(**base | kw)


def _run_data(test, n=400, rng=None):
    rng = rng or np.random.default_rng(0)
    s = np.linspace(-75, 75, n // 2)
    if test == "rack_drive":
        s = np.concatenate([s, s[::-1]])
        return {"rack_position": s, "pinion_angle": np.mod(40 + (s + 75) * 7.35, 360.0),
                "rack_roll": np.round(rng.normal(0, 0.02, s.size) / 0.0002) * 0.0002,
                "yoke_position": rng.normal(5, 3, s.size),
                "rack_force": np.where(np.arange(s.size) < s.size // 2, 166.0, -166.0) + rng.normal(0, 2, s.size)}
    theta = np.arange(n) * 0.3
    return {"pinion_angle": theta, "pinion_torque": 1.34 + rng.normal(0, 0.01, n),
            "rack_position": -75 + theta * 48.94 / 360}


def test_tdms_rewrites_the_example_byte_for_byte(tmp_path):
    example = BENCH / "GS26-00001_rack_drive.tdms"
    run = read_bench_tdms(example)
    raw = TdmsFile.read(example)["Bench"]
    names = {"Rack position": "rack_position", "Pinion angle": "pinion_angle", "Rack roll": "rack_roll",
             "Yoke position": "yoke_position", "Rack force": "rack_force"}
    data = {names[c.name]: c[:] for c in raw.channels()}
    out = write_bench_tdms(tmp_path / example.name, run.meta, data, rate_hz=100.0)
    assert out.read_bytes() == example.read_bytes()


@pytest.mark.parametrize("test", ["rack_drive", "pinion_drive"])
def test_tdms_round_trips_through_read_bench_tdms(tmp_path, test):
    data = _run_data(test)
    meta = _meta(test)
    run = read_bench_tdms(write_bench_tdms(tmp_path / f"x_{test}.tdms", meta, data, rate_hz=100.0))
    assert run.meta == BenchMeta(**{**meta.__dict__, "sample_rate_hz": 100.0})
    assert np.allclose(run.data.time, np.arange(len(data["rack_position"])) / 100.0)
    for channel, values in data.items():
        got = run.data[channel].to_numpy()
        if channel == "pinion_angle":
            got = np.mod(got, 360.0) if test == "rack_drive" else got - got[0] + values[0]
        assert np.allclose(got, values, atol=1e-9), channel
    assert list(run.data.direction.unique()) == ([1, -1] if test == "rack_drive" else [1])


@pytest.mark.parametrize("example", sorted(p.name for p in BENCH.glob("*.csv")))
def test_csv_rewrites_the_examples_byte_for_byte(tmp_path, example):
    path = BENCH / example
    run = read_bench_csv(path)
    units = dict(col.rstrip("]").split(" [") for col in path.read_text().splitlines()[9].split(","))
    data = {c: run.data[c].to_numpy() for c in units if c != "time"}
    if run.meta.test == "rack_drive":
        data["pinion_angle"] = np.mod(data["pinion_angle"], 360.0)     # single-turn encoder
    out = write_bench_csv(tmp_path / example, run.meta, data, rate_hz=run.meta.sample_rate_hz, units=units)
    assert out.read_bytes() == path.read_bytes()


CSV_UNITS = [
    {"rack_roll": "deg", "yoke_position": "um", "rack_force": "N"},
    {"rack_roll": "arcmin", "yoke_position": "mm", "rack_force": "kN"},
    {"rack_roll": "mrad", "yoke_position": "µm", "rack_force": "N"},
    {"pinion_torque": "N*m"},
    {"pinion_torque": "Nm"},
]


@pytest.mark.parametrize("units", CSV_UNITS, ids=lambda u: "-".join(u.values()))
def test_csv_unit_variants_round_trip_through_read_bench_csv(tmp_path, units):
    test = "pinion_drive" if "pinion_torque" in units else "rack_drive"
    data = _run_data(test, rng=np.random.default_rng(8))
    path = write_bench_csv(tmp_path / f"x_{test}.csv", _meta(test), data, rate_hz=100.0, units=units)
    text = path.read_bytes().decode("utf-8")
    assert "\r" not in text and "# sample_rate_hz: 100\n" in text
    for channel, unit in units.items():
        assert f"{channel} [{unit}]" in text
    run = read_bench_csv(path)
    # precision of the written digits, in canonical units
    tol = {"rack_position": 1e-4, "pinion_angle": 1e-3, "rack_roll": 1e-4, "yoke_position": 1e-4,
           "rack_force": 1e-2, "pinion_torque": 1e-4}
    for channel, values in data.items():
        got = run.data[channel].to_numpy()
        if channel == "pinion_angle" and test == "rack_drive":
            got = np.mod(got, 360.0)
            got = np.where(got > 359.99, got - 360.0, got)
            values = np.where(values > 359.99, values - 360.0, values)
        assert np.allclose(got, values, atol=tol[channel], rtol=1e-5), channel


def test_unit_conversion_is_the_inverse_of_the_declared_unit():
    assert from_canonical(np.array([1.0]), "rack_roll", "arcmin")[0] == pytest.approx(60.0)
    assert from_canonical(np.array([1.0]), "rack_roll", "mrad")[0] == pytest.approx(math.pi / 0.18)
    assert from_canonical(np.array([12.0]), "yoke_position", "mm")[0] == pytest.approx(0.012)
    assert from_canonical(np.array([165.0]), "rack_force", "kN")[0] == pytest.approx(0.165)
    with pytest.raises(ValueError):
        from_canonical(np.array([1.0]), "rack_roll", "furlong")
