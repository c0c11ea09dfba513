"""Issue 13, part 2: model-form checks compete with the physical effects.

The bench is made with assumptions the diagnosis does not have (rackqc.sample_data.hidden:
MODEL_ERRORS, OUTSIDE_EFFECTS); graded against the generator's truth. Small sets per test; the
rates over many gear sets are docs/diagnosis.md's table (tests/diagnose/rates.py).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rackqc.pipeline.diagnose import diagnose
from rackqc.pipeline.diagnose.diagnosis import MODEL_FORM_HANDICAP, is_plugin, physics_first, prepare
from rackqc.pipeline.diagnose.selection import Candidate
from rackqc.sample_data.hidden import OUTSIDE_CHANNEL
from rackqc.sample_data.plant import generate_plant

N_SETS = 3


def diagnosed(tmp_path, read_plant, seed_for, **plant):
    seed = seed_for(*sorted(f"{k}={v}" for k, v in plant.items()))
    truth = generate_plant(tmp_path, N_SETS, seed, **plant)
    return truth, [(case, diagnose(case.run, case.product, case.rack, case.prediction()))
                   for case in read_plant(tmp_path, seed)]


@pytest.mark.parametrize("error, term", [("engagement_shape", "engagement_shape"),
                                         ("position_shift", "position_shift")])
def test_a_wrong_baseline_is_reported_as_model_form_not_as_a_catalogue_effect(error, term, tmp_path, read_plant,
                                                                             seed_for):
    truth, runs = diagnosed(tmp_path, read_plant, seed_for, model_errors=(error,))
    for case, d in runs:
        # A 0.3-0.6 mm shift made a catalogue effect beside the finding in 3 of 10 gear sets while the
        # noise model stayed in the bench's frame (rates.py --sets 10 --seed 1 before the re-registration).
        assert d.missing == (), f"{case.label()}: {error} taken for {d.missing}"
        found = [u for u in d.unexplained if u.domain == "model_form" and u.detail["term"] == term]
        assert found, f"{case.label()}: {error} not reported: {[u.domain for u in d.unexplained]}"
        assert "not a physical effect" in found[0].description
        true = truth["gear_sets"][case.gear_set]["model_errors"][error]
        if error == "engagement_shape":       # the smoothstep blend: a = 1, c = 0
            assert found[0].detail["params"]["a"] == pytest.approx(1.0, abs=0.2), f"{case.label()}: {found[0]}"
        else:                                  # the exact shift b(s + δ) − b(s): δ itself, within 20 %
            assert found[0].detail["params"]["delta"] == pytest.approx(true, rel=0.2), \
                f"{case.label()}: δ {found[0].detail['params']} vs {true}"


def test_a_gain_below_the_cmm_floor_is_not_taken_for_a_catalogue_effect(tmp_path, read_plant, seed_for):
    """A constant 5-10 % gain lies inside the per-space span (the prediction is per-space values
    interpolated), below the CMM's floor here: it cannot be seen, and nothing is blamed for it."""
    _, runs = diagnosed(tmp_path, read_plant, seed_for, model_errors=("gain",))
    for case, d in runs:
        assert d.missing == (), f"{case.label()}: gain taken for {d.missing}"


# A ripple at 21 orders a revolution is periodic; at some phases the strokes cannot tell time from
# position (docs/diagnosis.md, "Limits"), so either periodic reading or the pinion-angle one counts.
@pytest.mark.parametrize("effect, domains", [("roll_gain_along_stroke", {"model_form"}),
                                             ("within_tooth_ripple", {"periodic_position", "periodic_time",
                                                                      "pinion_angle"})])
def test_an_effect_outside_the_catalogue_is_unexplained_on_its_channel(effect, domains, tmp_path, read_plant,
                                                                     seed_for):
    _, runs = diagnosed(tmp_path, read_plant, seed_for, hidden=(effect,))
    for case, d in runs:
        assert d.missing == (), f"{case.label()}: {effect} attributed to {d.missing}"
        mine = [u.domain for u in d.unexplained if u.channel == OUTSIDE_CHANNEL[effect]]
        assert domains & set(mine), f"{case.label()}: {[(u.channel, u.domain) for u in d.unexplained]}"


def test_model_form_terms_stay_out_of_the_candidates_and_the_json_contract(tmp_path, read_plant, seed_for):
    _, runs = diagnosed(tmp_path, read_plant, seed_for, model_errors=("engagement_shape",))
    data = runs[0][1].to_dict()
    assert not [c for c in data["candidates"] if c["effect"].startswith("model_form:")]
    assert {"model_form"} <= {u["domain"] for u in data["unexplained"]}


def test_a_shift_one_channel_refuses_is_that_channels_form_and_no_second_pass(tmp_path, read_plant, seed_for,
                                                                             monkeypatch):
    """A frame shift moves yoke travel and roll alike (diagnosis.shift_contradiction): a roll baseline
    read 0.4 mm off while the yoke's is not (what the multibody baseline's roll does) is reported as the
    roll's own form, nothing concluded, and the run is not moved into another frame; a true frame shift
    still is (the model_errors plant above)."""
    import numpy as np

    from rackqc.pipeline.diagnose import diagnosis
    from rackqc.pipeline.diagnose.model_form import shifted_along_stroke

    moves = []
    real = diagnosis.in_cmm_frame
    monkeypatch.setattr(diagnosis, "in_cmm_frame", lambda *a: moves.append(a[2]) or real(*a))
    seed = seed_for("one channel shifted")
    generate_plant(tmp_path / "clean", 2, seed)
    for case in read_plant(tmp_path / "clean", seed):
        kin = case.run.kinematics
        baseline = case.prediction().channels()
        baseline["rack_roll"] = shifted_along_stroke(np.asarray(baseline["rack_roll"], float),
                                                     np.asarray(kin.rack_position_mm, float),
                                                     np.asarray(kin.direction), 0.4)
        moves.clear()
        d = diagnose(case.run, case.product, case.rack, baseline)
        assert d.missing == (), f"{case.label()}: the roll's shift taken for {d.missing}"
        shift = [u for u in d.unexplained if u.domain == "model_form" and u.detail["term"] == "position_shift"]
        assert shift and shift[0].channel == "rack_roll", f"{case.label()}: {[u.detail for u in d.unexplained]}"
        assert shift[0].detail["params"]["delta"] == pytest.approx(-0.4, abs=0.08), case.label()
        assert shift[0].detail["frame_contradicted_by"]["channel"] == "yoke", case.label()
        assert "not the bench's and the CMM's frames" in shift[0].description
        assert moves == [], f"{case.label()}: moved into a frame by {moves}"
    seed = seed_for("frame shifted")
    generate_plant(tmp_path / "shifted", 2, seed, model_errors=("position_shift",))
    for case in read_plant(tmp_path / "shifted", seed):
        moves.clear()
        d = diagnose(case.run, case.product, case.rack, case.prediction())
        assert len(moves) == 1, f"{case.label()}: a frame shift not re-registered"
        assert not [u for u in d.unexplained if "frame_contradicted_by" in u.detail], case.label()


def test_a_plugin_as_good_as_a_model_form_term_goes_first_whatever_its_parameters(tmp_path, read_plant, seed_for):
    """diagnosis.physics_first: the χ² gains of plant seed 4087896215's GS26-00003, where the plug-in
    (2 parameters, ΔBIC −207.0) and the gain along the stroke (1 parameter, −217.0) explained the
    roll alike and the generic term took the finding. A built-in effect with the same numbers still
    yields to the model-form term: the catalogue keeps the ΔBIC comparison."""
    source = Path(__file__).parents[1] / "data" / "plugins" / "roll_gain_along_stroke.py"   # g0 and g1
    seed = seed_for("physics first")
    generate_plant(tmp_path / "plant", 1, seed)
    case = read_plant(tmp_path / "plant", seed)[0]
    problem = prepare(case.run, case.product, case.rack, case.prediction(), None, [source], model_form=True)
    assert is_plugin(problem, "roll_gain_along_stroke") and not is_plugin(problem, "rack_bow")
    assert not is_plugin(problem, "model_form:gain_along_stroke:roll")

    def candidate(name: str, criterion: float, k: int) -> Candidate:
        return Candidate(name, problem.channels_of(name), criterion, 0.5, {}, {}, {}, True, k=k)

    roll = problem.channels_of("model_form:gain_along_stroke:roll")
    ln_n = math.log(problem.samples(roll))
    generic = candidate("model_form:gain_along_stroke:roll", -217.0, 1)
    mine = candidate("roll_gain_along_stroke", -207.0, 2)
    assert [c.name for c in physics_first(problem)([generic, mine])] == [mine.name, generic.name]
    # The rule is the χ² gain within the handicap: a plug-in explaining clearly less waits.
    weaker = candidate("roll_gain_along_stroke", -217.0 + ln_n + MODEL_FORM_HANDICAP + 1.0, 2)
    assert [c.name for c in physics_first(problem)([generic, weaker])] == [generic.name, weaker.name]
    # The same numbers for a built-in effect: ΔBIC −207.0 against −217.0 + 10, the model form first.
    builtin = candidate("rack_bow", -207.0 + 0.1, 2)
    assert physics_first(problem)([generic, builtin])[0].name == generic.name
