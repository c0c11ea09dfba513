"""The effect registry: built-ins, entry points and plug-in files, merged; broken plug-ins warn, never crash."""

from __future__ import annotations

import importlib
import os
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.effects.builtin import BUILTIN_EFFECTS
from rackqc.effects.registry import (
    PLUGINS_ENV,
    available_effects,
    clear_cache,
    contract_problems,
    describe_effects,
    registered_effects,
)
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.diagnose import RunData, diagnose

GOOD = '''
import numpy as np
from rackqc.effects.base import Effect, Parameter

class {cls}(Effect):
    name = "{name}"
    physics = "a test effect: a constant on the roll"
    channels = ("rack_roll",)
    parameters = (Parameter("a", "deg", 0.0, -1.0, 1.0, amplitude=True),)

    def contribution(self, ctx, params):
        return {{"rack_roll": np.full(len(ctx.kinematics.time_s), params["a"])}}
'''


def write(folder: Path, stem: str, text: str) -> Path:
    path = folder / f"{stem}.py"
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


@pytest.fixture(autouse=True)
def fresh_registry(monkeypatch):
    monkeypatch.delenv(PLUGINS_ENV, raising=False)
    clear_cache()
    yield
    clear_cache()


def test_builtins_are_registered_as_builtin():
    entries = registered_effects()
    assert {n: e.cls for n, e in entries.items()} == BUILTIN_EFFECTS
    assert {e.source for e in entries.values()} == {"builtin"}


def test_one_file_adds_an_effect_by_argument_env_or_folder(tmp_path, monkeypatch):
    a = write(tmp_path, "tilt", GOOD.format(cls="Tilt", name="tilt"))
    folder = tmp_path / "more"
    folder.mkdir()
    write(folder, "lean", GOOD.format(cls="Lean", name="lean"))
    write(folder, "sway", GOOD.format(cls="Sway", name="sway"))
    assert "tilt" in available_effects([a]) and registered_effects([a])["tilt"].source == str(a.resolve())
    assert {"lean", "sway"} <= set(available_effects([folder]))
    monkeypatch.setenv(PLUGINS_ENV, os.pathsep.join([str(a), str(folder)]))
    assert {"tilt", "lean", "sway"} <= set(available_effects())
    assert set(BUILTIN_EFFECTS) <= set(available_effects())


def test_cache_is_keyed_on_files_and_mtimes(tmp_path):
    path = write(tmp_path, "tilt", GOOD.format(cls="Tilt", name="tilt"))
    first = available_effects([path])["tilt"]
    assert available_effects([path])["tilt"] is first              # cached
    write(tmp_path, "tilt", GOOD.format(cls="Tilt", name="tilt").replace("a test effect", "an edited effect"))
    later = time.time() + 5
    os.utime(path, (later, later))
    edited = available_effects([path])["tilt"]
    assert edited is not first and edited.physics.startswith("an edited effect")


def test_a_broken_plugin_warns_with_its_file_and_the_rest_still_loads(tmp_path):
    broken = write(tmp_path, "broken", "import numpy as np\nraise RuntimeError('bench manual missing')\n")
    syntax = write(tmp_path, "syntax", "def oops(:\n")
    good = write(tmp_path, "tilt", GOOD.format(cls="Tilt", name="tilt"))
    with pytest.warns(RuntimeWarning) as record:
        effects = available_effects([broken, syntax, good])
    messages = [str(w.message) for w in record]
    assert any(str(broken.resolve()) in m and "bench manual missing" in m for m in messages)
    assert any(str(syntax.resolve()) in m and "SyntaxError" in m for m in messages)
    assert "tilt" in effects and set(BUILTIN_EFFECTS) <= set(effects)


@pytest.mark.parametrize("change, reason", [
    (('name = "tilt"', 'name = ""'), "has no name"),
    (('physics = "a test effect: a constant on the roll"', 'physics = ""'), "no physics line"),
    (('channels = ("rack_roll",)', 'channels = ("roll",)'), "not canonical"),
    (('Parameter("a", "deg", 0.0, -1.0, 1.0', 'Parameter("a", "deg", 0.0, -float("inf"), 1.0'), "finite bounds"),
    (('Parameter("a", "deg", 0.0, -1.0, 1.0', 'Parameter("a", "deg", 2.0, -1.0, 1.0'), "guess 2.0 outside"),
    (('Parameter("a", "deg", 0.0, -1.0, 1.0', 'Parameter("a", "", 0.0, -1.0, 1.0'), "has no unit"),
])
def test_a_class_breaking_the_contract_is_left_out_with_the_reason(tmp_path, change, reason):
    path = write(tmp_path, "bad", GOOD.format(cls="Tilt", name="tilt").replace(*change))
    with pytest.warns(RuntimeWarning, match=reason) as record:
        effects = available_effects([path])
    assert str(path.resolve()) in str(record[0].message)
    assert "tilt" not in effects


def test_a_plugin_cannot_replace_a_builtin(tmp_path):
    path = write(tmp_path, "runout", GOOD.format(cls="MyRunout", name="pinion_runout"))
    with pytest.warns(RuntimeWarning, match="already defined by builtin"):
        effects = available_effects([path])
    assert effects["pinion_runout"] is BUILTIN_EFFECTS["pinion_runout"]


def test_entry_points_of_installed_distributions(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    write(site, "whine_effects", GOOD.format(cls="GearWhine", name="gear_whine"))
    info = site / "whine_effects-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: whine-effects\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[rackqc.effects]\ngear_whine = whine_effects:GearWhine\n"
                                           "ghost = no_such_module:Ghost\n")
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    clear_cache()
    with pytest.warns(RuntimeWarning, match="entry point ghost = no_such_module:Ghost"):
        entries = registered_effects()
    assert entries["gear_whine"].source == "entry point gear_whine = whine_effects:GearWhine"
    assert entries["gear_whine"].cls.__name__ == "GearWhine"


def test_describe_effects_rows_for_the_cli(tmp_path):
    path = write(tmp_path, "tilt", GOOD.format(cls="Tilt", name="tilt"))
    rows = {r["name"]: r for r in describe_effects([path])}
    assert rows["tilt"]["source"] == str(path.resolve()) and rows["tilt"]["channels"] == ["rack_roll"]
    assert rows["tilt"]["parameters"] == [{"name": "a", "unit": "deg", "lower": -1.0, "upper": 1.0, "guess": 0.0,
                                           "amplitude": True, "doc": ""}]
    runout = rows["pinion_runout"]
    assert runout["source"] == "builtin" and runout["physics"] and runout["parameters"][0]["unit"] == "um"


def test_contract_problems_of_a_non_effect():
    assert contract_problems(int) == ["is not a subclass of rackqc.effects.base.Effect"]


def test_an_effect_failing_on_a_run_is_left_out_of_its_diagnosis_with_a_warning(tmp_path):
    code = GOOD.format(cls="Fragile", name="fragile")
    path = write(tmp_path, "fragile", code.replace("return {", 'raise ZeroDivisionError("no bench here")\n        return {'))
    product = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
    kin = Kinematics.rack_drive(product)
    rack = RackGeometry.perfect(product)
    baseline = AnalyticalModel(product).predict(rack, kin)
    rng = np.random.default_rng(0)
    run = RunData("GS", "rack_drive", kin, {"rack_roll": baseline.rack_roll_deg + rng.normal(0, 1e-3, kin.time_s.size)})
    with pytest.warns(RuntimeWarning, match="fragile.*no bench here"):
        report = diagnose(run, product, rack, baseline, plugins=[path])
    assert "fragile" not in {c.name for c in report.candidates} and report.missing == ()
