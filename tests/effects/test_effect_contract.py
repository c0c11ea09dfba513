"""Every registered effect keeps the Effect contract; the plug-in example of docs/effects.md works."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.channels import PREDICTED
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.effects.base import EffectContext
from rackqc.effects.builtin import for_product
from rackqc.effects.registry import available_effects, contract_problems, registered_effects
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.diagnose import RunData, diagnose

ROOT = Path(__file__).parents[2]
SAMPLE_PLUGINS = Path(__file__).parent / "plugins"
DOC = ROOT / "docs" / "effects.md"
REGISTERED = registered_effects([SAMPLE_PLUGINS])


@pytest.fixture(scope="module")
def product():
    return read_product(ROOT / "tests" / "data" / "products" / "RP7-M20.toml")


@pytest.fixture(scope="module", params=["rack_drive", "pinion_drive"])
def ctx(request, product):
    kin = getattr(Kinematics, request.param)(product)
    kin = Kinematics(kin.time_s, kin.rack_position_mm, kin.direction, kin.pinion_angle_deg + 77.0)
    rack = RackGeometry.perfect(product)
    return EffectContext(kin, product, rack, AnalyticalModel(product).predict(rack, kin).channels())


def check_contract(cls, ctx) -> None:
    assert contract_problems(cls) == []
    assert cls.name.isidentifier() and cls.physics.strip() and "\n" not in cls.physics
    assert cls.channels and set(cls.channels) <= set(PREDICTED)
    effect = for_product(cls, ctx.product)
    assert effect.parameters and any(p.amplitude for p in effect.parameters)
    for p in effect.parameters:
        assert p.unit and np.isfinite([p.lower, p.upper, p.guess]).all() and p.lower < p.upper
        assert p.lower <= p.guess <= p.upper
    n = len(ctx.kinematics.time_s)
    rng = np.random.default_rng(0)
    for params in [effect.defaults()] + [{p.name: rng.uniform(p.lower, p.upper) for p in effect.parameters}
                                         for _ in range(3)]:
        out = effect.contribution(ctx, params)
        assert set(out) == set(cls.channels), f"{cls.name} returns {sorted(out)}, declares {cls.channels}"
        for values in out.values():
            values = np.asarray(values)
            assert values.shape == (n,) and np.all(np.isfinite(values))
    zero = {p.name: 0.0 if p.amplitude else p.guess for p in effect.parameters}
    for channel, values in effect.contribution(ctx, zero).items():
        assert np.allclose(values, 0.0), f"{cls.name}: zero amplitude still changes {channel}"


@pytest.mark.parametrize("name", sorted(REGISTERED), ids=lambda n: f"{n}[{REGISTERED[n].source.split('/')[-1]}]")
def test_every_registered_effect_keeps_the_contract(name, ctx):
    check_contract(REGISTERED[name].cls, ctx)


def test_the_sample_plugin_is_among_them():
    assert REGISTERED["bench_vibration"].source.endswith("bench_vibration.py")


def doc_example() -> str:
    """The first Python block after the heading 'A complete example'."""
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## A complete example", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_docs_example_loads_through_the_registry_and_fits(tmp_path, product):
    code = doc_example()
    assert 15 <= len(code.strip().splitlines()) <= 25          # "about 20 lines"
    path = tmp_path / "rack_ripple.py"
    path.write_text(code, encoding="utf-8")
    cls = available_effects([path])["rack_ripple"]
    assert registered_effects([path])["rack_ripple"].source == str(path.resolve())

    kin = Kinematics.rack_drive(product, pinion_zero_deg=200.0)
    rack = RackGeometry.perfect(product)
    baseline = AnalyticalModel(product).predict(rack, kin)
    ctx = EffectContext(kin, product, rack, baseline.channels())
    check_contract(cls, ctx)
    true = {"a_cos": 3.0, "a_sin": -1.5}
    rng = np.random.default_rng(1)
    measured = {name: values + rng.normal(0.0, 0.4 if name == "yoke_position" else 1e-3, len(values)) + 5.0
                for name, values in baseline.channels().items() if name != "pinion_torque"}
    measured["yoke_position"] = measured["yoke_position"] + cls().contribution(ctx, true)["yoke_position"]
    run = RunData("GS-DOC", "rack_drive", kin, measured)
    without = diagnose(run, product, rack, baseline)
    assert without.missing == () and without.unexplained[0].domain == "periodic_position"
    assert without.unexplained[0].detail["orders_per_pitch"] == pytest.approx(2.0, abs=0.02)
    found = diagnose(run, product, rack, baseline, plugins=[path])
    assert found.missing == ("rack_ripple",)
    assert found.candidates[0].params == pytest.approx(true, rel=0.05)
