"""The stored report follows the contract, survives JSON, and aggregates over a population."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rackqc.physics.analytical import AnalyticalModel
from rackqc.pipeline.diagnose import Diagnosis, diagnose, diagnose_population

CONTRACT = {"gear_set", "model", "channels", "candidates", "missing", "unexplained"}
CHANNEL_KEYS = {"rms_residual", "noise_floor", "unit", "structured"}
CANDIDATE_KEYS = {"effect", "channel", "explained_fraction", "criterion", "params", "plausible"}
UNEXPLAINED_KEYS = {"channel", "description", "fraction_of_residual"}


@pytest.fixture(scope="module")
def reports(plant_cases):
    cases = plant_cases(("pinion_runout",), 3)
    return [diagnose(c.run, c.product, c.rack, c.prediction()) for c in cases]


def test_json_follows_the_contract(reports):
    for report in reports:
        data = json.loads(report.to_json())
        assert CONTRACT <= set(data) and data["model"] == "analytical"
        assert set(data["channels"]) == {"yoke", "roll", "force"}
        for values in data["channels"].values():
            assert CHANNEL_KEYS <= set(values) and isinstance(values["structured"], bool)
        assert data["channels"]["yoke"]["unit"] == "um" and data["channels"]["yoke"]["structured"] is True
        for c in data["candidates"]:
            assert CANDIDATE_KEYS <= set(c) and 0.0 <= c["explained_fraction"] <= 1.0
            assert all(part in {"yoke", "roll", "force", "torque"} for part in c["channel"].split("+"))
        assert data["missing"] == ["pinion_runout"] and data["candidates"][0]["effect"] == "pinion_runout"
        assert isinstance(data["unexplained"], list)
        for u in data["unexplained"]:
            assert UNEXPLAINED_KEYS <= set(u)
        assert Diagnosis.from_json(report.to_json()).to_dict() == data


def test_unexplained_structure_is_described_when_no_candidate_explains_it(plant_cases):
    case = plant_cases(("pinion_runout",), 3)[0]
    d = diagnose(case.run, case.product, case.rack, case.prediction(), effects=["yoke_friction", "thermal_drift"])
    assert d.missing == (), case.label()
    top = d.unexplained[0]
    # A runout is locked to position; only at the phases where the strokes cannot tell (docs/diagnosis.md)
    # may its line read as one in time, and then the report says so.
    assert top.channel == "yoke_position" and (top.domain in {"pinion_angle", "periodic_position"}
                                               or top.detail.get("ambiguous")), f"{case.label()}: {d.unexplained}"
    assert "no candidate effect explains it" in top.description
    pinion = next(u for u in d.unexplained if u.domain == "pinion_angle")
    assert pinion.detail["orders_per_revolution"] == [1] and pinion.fraction_of_residual > 0.8, \
        f"{case.label()}: {d.unexplained}"


def test_population_counts_missing_effects_and_spreads_their_parameters(reports, plant_cases):
    clean = [diagnose(c.run, c.product, c.rack, c.prediction()) for c in plant_cases((), 42)[:3]]
    texts = [r.to_json() for r in reports] + [r.to_dict() for r in clean]
    summary = diagnose_population(texts)
    (group,) = summary.groups
    assert group["n_sets"] == 6 and group["none_missing"] == 3
    (runout,) = group["effects"]
    assert runout["effect"] == "pinion_runout" and runout["missing_count"] == 3 and runout["missing_share"] == 0.5
    e = runout["params"]["e"]
    assert e["n"] == 3 and e["min"] <= e["p50"] <= e["max"]
    assert runout["params"]["size"]["mean"] == pytest.approx(e["mean"])      # one amplitude: its size
    assert set(summary.params["param"]) == {"e", "psi", "size"}
    by_set = diagnose_population(reports, by={reports[0].gear_set: "batch A"})    # e.g. pinion batch
    assert {g["group"]: g["n_sets"] for g in by_set.groups} == {"batch A": 1, None: 2}
    by_day = diagnose_population(reports, by="day")
    assert [g["n_sets"] for g in by_day.groups] == [3]
    by_fn = diagnose_population(reports, by=lambda d: len(d["missing"]))
    assert [g["group"] for g in by_fn.groups] == [1]
    json.dumps(summary.to_dict())


def test_a_run_without_baseline_says_so(plant_cases):
    case = plant_cases(("pinion_runout",), 3)[0]
    rack = case.rack.with_changes(position_mm=np.where(np.arange(case.rack.n_spaces) == 6, np.nan,
                                                       case.rack.position_mm))
    d = diagnose(case.run, case.product, rack, AnalyticalModel(case.product).predict(rack, case.run.kinematics))
    assert d.channels == () and d.missing == () and "spaces [7]" in d.note
    assert json.loads(d.to_json())["note"] == d.note
