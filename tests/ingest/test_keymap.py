"""KeyMap: plant characteristic names -> contract keys, as configuration."""

from __future__ import annotations

import pytest

from rackqc.domain.errors import ReadError
from rackqc.domain.records import KIND_UNITS
from rackqc.pipeline.ingest.keymap import KeyMap, kind_factor

GERMAN = {
    r"Flankenlinie links (?P<jj>\d+)": "HELIX_L_{jj:02d}",
    r"Flankenlinie rechts (?P<jj>\d+)": "HELIX_R_{jj:02d}",
    r"Teilung (\d+)": "PITCH_{0:02d}",
}


@pytest.mark.parametrize("kind", sorted(KIND_UNITS))
def test_contract_keys_map_to_themselves(kind):
    assert KeyMap().resolve(f"{kind}_07") == (f"{kind}_07", kind, 7)


@pytest.mark.parametrize("name", ["POS_1", "POS_001", "pos_01", "HELIX_X_01", "POS01", "Diameter", ""])
def test_other_names_are_unmapped(name):
    assert KeyMap().resolve(name) is None


def test_patterns_fill_templates_with_integer_groups():
    km = KeyMap(GERMAN)
    assert km.resolve("Flankenlinie links 7") == ("HELIX_L_07", "HELIX_L", 7)
    assert km.resolve("Flankenlinie rechts 12") == ("HELIX_R_12", "HELIX_R", 12)
    assert km.resolve("Teilung 3") == ("PITCH_03", "PITCH", 3)  # positional group
    assert km.resolve("Flankenlinie links") is None  # fullmatch, not search
    assert km.resolve("POS_05") == ("POS_05", "POS", 5)  # identity still built in


def test_contract_keys_win_over_patterns():
    km = KeyMap({r"POS_(?P<jj>\d+)": "PITCH_{jj:02d}"})
    assert km.resolve("POS_01") == ("POS_01", "POS", 1)


@pytest.mark.parametrize("template", ["HELIX_X_{jj:02d}", "HELIX_L_{jj}{jj}{jj}", "HELIX_L_{nope}"])
def test_template_that_gives_no_contract_key_is_a_configuration_error(template):
    km = KeyMap({r"Flanke (?P<jj>\d+)": template})
    with pytest.raises(ValueError, match="Flanke"):
        km.resolve("Flanke 7")


def test_invalid_regex_is_refused_at_construction():
    with pytest.raises(ValueError, match="not a valid regex"):
        KeyMap({r"Flanke (?P<jj>\d+": "HELIX_L_{jj:02d}"})


def test_from_toml_reads_the_characteristics_table(tmp_path):
    path = tmp_path / "keymap.toml"
    path.write_text(
        "[characteristics]\n"
        "'Flankenlinie links (?P<jj>\\d+)' = \"HELIX_L_{jj:02d}\"\n"
        "'Lage Zahnluecke (?P<jj>\\d+)' = \"POS_{jj:02d}\"\n",
        encoding="utf-8",
    )
    km = KeyMap.from_toml(path)
    assert km.resolve("Flankenlinie links 3") == ("HELIX_L_03", "HELIX_L", 3)
    assert km.resolve("Lage Zahnluecke 25") == ("POS_25", "POS", 25)
    assert km.resolve("OVERBALL_02") == ("OVERBALL_02", "OVERBALL", 2)


@pytest.mark.parametrize(
    "text, match",
    [
        ("[other]\n'a' = \"POS_01\"\n", r"\[characteristics\]: table missing"),
        ("[characteristics]\n'a (?P<jj>\\d+' = \"POS_{jj:02d}\"\n", "not a valid regex"),
        ("[characteristics]\n'a' = 7\n", "template is int"),
        ("[characteristics]\n'a' = \n", "line 2: not valid TOML"),
    ],
)
def test_from_toml_errors_name_the_file(tmp_path, text, match):
    path = tmp_path / "keymap.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ReadError, match=match) as info:
        KeyMap.from_toml(path)
    assert "keymap.toml" in str(info.value)


@pytest.mark.parametrize(
    "kind, unit, factor",
    [("PITCH", "mm", 1000.0), ("PITCH", "\u00b5m", 1.0), ("PITCH", "\u03bcm", 1.0),
     ("FORM_L", "um", 1.0), ("POS", "µm", 0.001), ("POS", "mm", 1.0), ("HELIX_L", "°", 1.0),
     ("PRESS_R", "deg", 1.0), ("OVERBALL", None, 1.0), ("OVERBALL", "", 1.0)],
)
def test_kind_factor_converts_to_canonical_units(kind, unit, factor):
    assert kind_factor(kind, unit) == factor


@pytest.mark.parametrize("kind, unit", [("PITCH", "deg"), ("HELIX_L", "mm"), ("POS", "cm"), ("HELIX_R", "rad")])
def test_kind_factor_refuses_units_that_do_not_fit(kind, unit):
    with pytest.raises(ValueError, match=f"{unit}.*{kind}"):
        kind_factor(kind, unit)
