"""Proof: two (and three) hidden effects are all found; with none hidden, nothing is claimed missing."""

from __future__ import annotations

import pytest

from rackqc.pipeline.diagnose import diagnose, diagnose_population

PAIRS = [("pinion_runout", "rack_bow"), ("yoke_friction", "pinion_helix"), ("thermal_drift", "pinion_pitch"),
         ("pinion_runout", "yoke_friction", "rack_bow")]
N_PAIR_SETS = 2
N_NULL_SETS = 42          # at least 40 with a baseline (see conftest.read_cases)


@pytest.mark.parametrize("pair", PAIRS, ids="+".join)
def test_two_or_three_hidden_effects_are_all_found_and_adding_them_fixes_the_error(pair, plant_cases,
                                                                                  check_out_of_sample):
    for case in plant_cases(pair, N_PAIR_SETS):
        d = diagnose(case.run, case.product, case.rack, case.prediction())
        assert set(d.missing) == set(pair), \
            f"{case.label()}: hid {pair}, mesh phase {d.mesh_phase:.3f}, diagnosis says missing {d.missing}"
        check_out_of_sample(case, d.missing, d)


def test_nothing_hidden_nothing_missing_in_95_percent_of_gear_sets(plant_cases):
    cases = plant_cases((), N_NULL_SETS)
    reports = [diagnose(c.run, c.product, c.rack, c.prediction()) for c in cases]
    claimed = {r.gear_set: r.missing for r in reports if r.missing}
    assert len(cases) >= 40
    assert len(claimed) <= 0.05 * len(cases), f"seed {cases[0].seed}: effects claimed on a clean plant: {claimed}"
    summary = diagnose_population(reports, by="station")
    assert sum(g["n_sets"] for g in summary.groups) == len(cases)
    assert sum(g["none_missing"] for g in summary.groups) == len(cases) - len(claimed)
