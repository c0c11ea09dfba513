"""Issue 13, part 2: the difference between the analytical and the multibody prediction competes as a
model-form term when both predictions are at hand.

A clean generated gear set's yoke travel and roll are moved onto the multibody model's (the bench then
follows the multibody model, which the analytical baseline is not): graded against that truth (g = 1).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from rackqc.physics.multibody.model import MultibodyModel
from rackqc.pipeline.diagnose import diagnose
from rackqc.sample_data.plant import generate_plant


@pytest.fixture(scope="module")
def bench_follows_multibody(tmp_path_factory, read_plant, seed_for):
    seed = seed_for("model_difference")
    out = tmp_path_factory.mktemp("model_difference")
    generate_plant(out, 1, seed)
    case = read_plant(out, seed)[0]
    analytical = case.prediction().channels()
    multibody = MultibodyModel(case.product).predict(case.rack, case.run.kinematics).channels()
    measured = dict(case.run.measured)
    for ch in ("yoke_position", "rack_roll"):
        measured[ch] = measured[ch] + (multibody[ch] - analytical[ch])
    return case, replace(case.run, measured=measured), analytical, multibody


def test_a_bench_that_follows_the_other_model_is_reported_as_model_form_with_g_near_1(bench_follows_multibody):
    case, run, analytical, multibody = bench_follows_multibody
    d = diagnose(run, case.product, case.rack, analytical, other_prediction=multibody, other_model="multibody")
    assert d.missing == (), f"{case.label()}: {d.missing}"
    found = [u for u in d.unexplained if u.domain == "model_form" and u.detail["term"] == "model_difference"]
    assert found, f"{case.label()}: {[(u.domain, u.detail.get('term')) for u in d.unexplained]}"
    for u in found:
        assert u.detail["params"]["g"] == pytest.approx(1.0, abs=0.1), f"{case.label()}: {u.detail}"
        assert "multibody prediction's difference" in u.description and "not a physical effect" in u.description


def test_without_the_other_prediction_there_is_no_such_term(bench_follows_multibody):
    case, run, analytical, _ = bench_follows_multibody
    d = diagnose(run, case.product, case.rack, analytical)
    assert not [u for u in d.unexplained if u.detail.get("term") == "model_difference"]
