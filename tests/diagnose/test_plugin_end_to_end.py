"""Proof of the plug-in path: an effect no list has is seen as unexplained structure, written as one
file, loaded through the registry, named missing, and its out-of-sample error falls."""

from __future__ import annotations

import runpy
import shutil
from pathlib import Path

import pytest

from rackqc.effects.registry import PLUGINS_ENV, available_effects
from rackqc.pipeline.diagnose import diagnose, out_of_sample_error
from rackqc.sample_data.plant import generate_plant

#: The sample plug-in, one file as a user writes it; the test copies it into a fresh folder.
SOURCE = Path(__file__).parents[1] / "effects" / "plugins" / "bench_vibration.py"
FREQUENCY_HZ = runpy.run_path(str(SOURCE))["FREQUENCY_HZ"]


@pytest.fixture
def plugin_folder(tmp_path):
    folder = tmp_path / "plugins"
    folder.mkdir()
    shutil.copy(SOURCE, folder / SOURCE.name)
    return folder


def test_a_new_effect_is_unexplained_until_its_plugin_is_loaded(plugin_folder, tmp_path, monkeypatch,
                                                               read_plant, seed_for):
    seed = seed_for("bench_vibration")
    with monkeypatch.context() as env:           # the plant hides the plug-in through the registry
        env.setenv(PLUGINS_ENV, str(plugin_folder))
        assert "bench_vibration" in available_effects()
        generate_plant(tmp_path / "plant", 2, seed, hidden=("bench_vibration",))
    assert "bench_vibration" not in available_effects()
    leftovers = []
    for case in read_plant(tmp_path / "plant", seed):
        baseline = case.prediction()
        without = diagnose(case.run, case.product, case.rack, baseline)
        assert "bench_vibration" not in without.missing and not without.missing, \
            f"{case.label()}: built-ins claimed {without.missing}"
        assert without.unexplained, f"{case.label()}: no unexplained structure reported"
        top = without.unexplained[0]
        assert top.channel == "yoke_position" and top.domain == "periodic_time" and "in time" in top.description, \
            f"{case.label()}: {top}"
        assert top.detail["frequency_hz"] == pytest.approx(FREQUENCY_HZ, abs=0.02)
        assert top.fraction_of_residual > 0.5

        with_plugin = diagnose(case.run, case.product, case.rack, baseline, plugins=[plugin_folder])
        assert with_plugin.missing == ("bench_vibration",), f"{case.label()}: missing {with_plugin.missing}"
        found = with_plugin.candidates[0]
        true = case.truth["effects"]["bench_vibration"]
        assert found.params["amplitude"] == pytest.approx(true["amplitude"], rel=0.15), case.label()
        assert not [u for u in with_plugin.unexplained if u.domain == "periodic_time"], \
            f"{case.label()}: the vibration is still left: {with_plugin.unexplained}"
        # Anything else left is what a clean gear set shows as often: weak periodic or pinion-locked
        # structure at the screen's false-alarm rate, 8 of 239 clean gear sets (docs/diagnosis.md);
        # the session seed 1722061506 left a 1.1 µm order-1 pattern on one of its two. Both at once
        # would be a fault of the plug-in's fit, not chance (about 1 in 1,000).
        leftovers.append(with_plugin.unexplained)

        before = out_of_sample_error(case.run, case.product, case.rack, baseline, [])
        after = out_of_sample_error(case.run, case.product, case.rack, baseline, ["bench_vibration"],
                                    plugins=[plugin_folder])
        floor = next(c.noise_floor for c in with_plugin.channels if c.channel == "yoke_position")
        assert after["yoke"] < 0.5 * before["yoke"] and after["yoke"] <= 1.5 * floor, \
            f"{case.label()}: out-of-sample yoke {before['yoke']:.3g} -> {after['yoke']:.3g}, floor {floor:.3g}"
    assert sum(bool(u) for u in leftovers) <= 1, f"structure left after the plug-in on every gear set: {leftovers}"
