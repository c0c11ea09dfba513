"""The README's walk-through, run as written (parsed from README.md, so the test fails when the
README drifts from the commands), and every citation of a docs/formats.md section."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest
from cli.conftest import rackqc

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def walk_through() -> list[list[str]]:
    """The commands of the README's block after ``<!-- walk-through -->``, comments removed."""
    block = re.search(r"<!-- walk-through -->\s*```bash\n(.*?)```", README, re.S)
    assert block, "README.md has no walk-through block"
    commands = [shlex.split(line, comments=True) for line in block.group(1).splitlines()]
    commands = [c for c in commands if c]
    assert commands and all(c[0] == "rackqc" for c in commands), commands
    return [c[1:] for c in commands]


def plugin_example() -> str:
    """docs/effects.md's complete example, the file the README says to save as rack_ripple.py."""
    text = (ROOT / "docs" / "effects.md").read_text(encoding="utf-8")
    return re.search(r"Save this as `rack_ripple.py`.*?```python\n(.*?)```", text, re.S).group(1)


@pytest.mark.slow
def test_the_readme_walk_through_runs_as_written_and_says_what_it_shows(tmp_path):
    (tmp_path / "rack_ripple.py").write_text(plugin_example(), encoding="utf-8")
    outputs = {}
    for args in walk_through():
        ran = rackqc(*args, cwd=tmp_path, timeout=900)
        assert ran.code == 0 and "Traceback" not in ran.err, (args, ran.err)
        outputs.setdefault(" ".join(args), []).append(ran.out)
    assert "missing pinion_runout" in outputs["diagnose --serial GS26-00001"][0]
    assert "rack_ripple" in outputs["effects list --plugins rack_ripple.py"][0]
    assert "GS26-" in outputs["list"][0]
    errors = {r["version"]: r["yoke_median"] for r in
              json.loads(rackqc("models", "--json", cwd=tmp_path).out)}
    assert errors["analytical+pinion_runout"] < errors["analytical"] / 5
    # The README's numbers are this run's.
    for version in ("analytical", "analytical+pinion_runout"):
        assert f"{errors[version]:.1f} µm" in README, (version, errors[version])


def test_every_cited_section_of_formats_md_exists():
    headings = {h.strip() for h in re.findall(r"^#+ (.+)$", (ROOT / "docs" / "formats.md").read_text("utf-8"), re.M)}
    cited = {}
    for path in [*ROOT.glob("rackqc/**/*.py"), *ROOT.glob("docs/*.md"), ROOT / "README.md", *ROOT.glob("tests/**/*.py")]:
        for section in re.findall(r"formats\.md`{0,2}, \"([^\"]+)\"", path.read_text(encoding="utf-8")):
            cited.setdefault(section, path.relative_to(ROOT))
    assert cited, "no citation found: the pattern is wrong"
    assert {s: p for s, p in cited.items() if s not in headings} == {}


def test_the_mapping_example_of_formats_md_maps_as_it_says(tmp_path):
    from rackqc.pipeline.ingest.keymap import KeyMap

    text = (ROOT / "docs" / "formats.md").read_text(encoding="utf-8")
    example = re.search(r"```toml\n(# rackqc.toml.*?)```", text, re.S).group(1)
    (tmp_path / "rackqc.toml").write_text(example, encoding="utf-8")
    keymap = KeyMap.from_toml(tmp_path / "rackqc.toml")
    assert keymap.resolve("Flankenlinie links 7") == ("HELIX_L_07", "HELIX_L", 7)
    assert keymap.resolve("Flankenlinie rechts 12") == ("HELIX_R_12", "HELIX_R", 12)
    assert keymap.resolve("Eingriffswinkel R 3") == ("PRESS_R_03", "PRESS_R", 3)
    assert keymap.resolve("Teilung 10") == ("PITCH_10", "PITCH", 10)
    assert keymap.resolve("POS_01") == ("POS_01", "POS", 1) and keymap.resolve("Diameter") is None
