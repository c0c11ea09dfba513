"""What the command line prints: text from files, serials and messages is never markup; tables fit
the terminal or fall back to one record per line, and no number is split; rackqc list."""

from __future__ import annotations

import json

from cli.conftest import rackqc

from rackqc.cli.reports import column_widths, pieces, record_lines

HEADER = """# gear_set_serial: GS26-09999
# rack_serial: RK26-09999
# pinion_serial: PN26-09999
# product: RP7-M20
# test: {test}
# station: EOL-3
# operator: 4711
# start_time: 2026-11-30T09:02:00
# sample_rate_hz: 100
{columns}
0.000,0.000,1.3405,-75.0000
0.010,0.300,1.3457,-74.9592
"""


def test_brackets_in_a_file_and_in_a_message_are_printed_as_they_are(tmp_path):
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    columns = "time [s],pinion_angle [deg],pinion_torque [N*m],rack_position [mm]"
    (inbox / "a_test.csv").write_text(HEADER.format(test="[/]", columns=columns), encoding="utf-8")
    (inbox / "b_unit.csv").write_text(HEADER.format(test="pinion_drive", columns=columns.replace(" [s]", "")),
                                      encoding="utf-8")
    ran = rackqc("ingest", str(inbox), "--data", str(tmp_path / "data"))
    assert ran.code == 3 and "Traceback" not in ran.err, ran.err
    assert "unknown test '[/]'" in ran.err
    assert "column name 'time' has no [unit] (expected 'name [unit]', e.g. 'rack_roll [deg]')" in ran.err


def test_a_serial_with_markup_is_named_literally(demo_store):
    ran = rackqc("diagnose", "--serial", "[bold red]GS26[/]", "--data", str(demo_store))
    assert ran.code == 2 and "gear set '[bold red]GS26[/]' is not in the store" in ran.err


def test_no_number_is_split_at_80_columns_and_a_narrow_terminal_gets_records(demo_store):
    numbers = json.loads(rackqc("models", "--json", "--data", str(demo_store)).out)
    for width in ("80", "100", "40"):
        text = rackqc("models", "--data", str(demo_store), env={"COLUMNS": width}).out
        lines = text.splitlines()
        assert all(len(line) <= int(width) for line in lines if "─" in line or "━" in line), text
        for record in numbers:
            for key in ("yoke_median", "roll_median", "force_mean", "torque_mean"):
                assert any(f"{record[key]:.4g}" in line for line in lines), (width, key, text)
    narrow = rackqc("models", "--data", str(demo_store), env={"COLUMNS": "40"}).out
    assert "┃" not in narrow and narrow.splitlines()[1].startswith("version: analytical")


def test_column_widths_keep_every_number_whole_or_refuse():
    columns, rows = ("gear set", "yoke travel p-p [µm]"), [["GS26-00001", "38.09 / 0.001812"]]
    assert pieces("e=5.562 um, psi=51.8 deg") == ["e=5.562", "um,", "psi=51.8", "deg"]
    assert pieces("0.001841 / 0.001812") == ["0.001841", "/", "0.001812"]
    assert column_widths(columns, rows, 200) == [10, 20]
    assert column_widths(columns, rows, 10 + 8 + 7) == [10, 8]          # the longest number, no less
    assert column_widths(columns, rows, 10 + 8 + 6) is None
    assert record_lines(columns, rows) == ["gear set: GS26-00001   yoke travel p-p [µm]: 38.09 / 0.001812"]


def test_list_names_gear_sets_racks_and_days_with_filters(demo_store):
    every = json.loads(rackqc("list", "--json", "--limit", "100", "--data", str(demo_store)).out)
    assert len(every) == 30 and {r["verdict"] for r in every} <= {"pass", "fail", "unknown"}
    assert [r["tested_at"] for r in every] == sorted((r["tested_at"] for r in every), reverse=True)
    station = every[0]["station"]
    mine = json.loads(rackqc("list", "--json", "--station", station, "--data", str(demo_store)).out)
    assert {r["serial"] for r in mine} == {r["serial"] for r in every if r["station"] == station}
    verdict = every[0]["verdict"]
    judged = json.loads(rackqc("list", "--json", "--verdict", verdict, "--limit", "100",
                               "--data", str(demo_store)).out)
    assert {r["serial"] for r in judged} == {r["serial"] for r in every if r["verdict"] == verdict}
    day = every[0]["tested_at"][:10]
    days = json.loads(rackqc("list", "days", "--json", "--data", str(demo_store)).out)
    assert days == [{"day": day, "gear_sets": 30, "stations": len({r["station"] for r in every}),
                     "pass": sum(r["verdict"] == "pass" for r in every),
                     "fail": sum(r["verdict"] == "fail" for r in every),
                     "unknown": sum(r["verdict"] == "unknown" for r in every)}]
    assert json.loads(rackqc("list", "--json", "--day", "2026-12-01", "--data", str(demo_store)).out) == []
    racks = json.loads(rackqc("list", "racks", "--json", "--limit", "3", "--data", str(demo_store)).out)
    assert len(racks) == 3 and all(r["reports"] >= 1 and r["gear_set"] for r in racks)
    table = rackqc("list", "--limit", "5", "--data", str(demo_store))
    assert every[0]["serial"] in table.out and "25 more" in table.err
