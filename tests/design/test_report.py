"""The pure parts of the tolerance report: the what-if's CMM gate, its argument, the plant check's interval."""

from __future__ import annotations

from datetime import date

import pandas as pd
import pytest

from rackqc.design.montecarlo import Tally
from rackqc.design.tolerance import agreement, cmm_gate, parse_what_if


def _gear_set(helix_l, helix_r, bench):
    status = {"yoke_clearance": bench, "rack_force": "pass", "pinion_torque": "pass", "rack_roll": "pass"}
    return {"tested_on": date(2026, 11, 30), "helix_slope_l_class": helix_l, "helix_slope_r_class": helix_r,
            "profile_slope_l_class": 5, "profile_slope_r_class": 5, "single_pitch_class": 5,
            "cumulative_pitch_class": 5, **status}


def test_cmm_gate_counts_by_the_worse_flank_and_the_bench():
    month = pd.DataFrame([_gear_set(5, 7, "fail"),      # R flank class 7 > 6: stopped, failed at the bench
                          _gear_set(7, 4, "pass"),      # stopped, but the bench passed it
                          _gear_set(6, 6, "fail"),      # class 6 passes the gate: still fails at the bench
                          _gear_set(None, 5, "fail"),   # L unknown, R 5: not stopped
                          _gear_set(3, 3, "pass")])
    gate = cmm_gate(month, "helix", 6)
    assert gate == {"gear_sets": 5, "from": "2026-11-30", "to": "2026-11-30", "stopped_at_cmm": 2,
                    "failed_at_bench": 3, "scrapped_at_cmm_instead_of_bench": 1, "stopped_but_passed_bench": 1,
                    "still_failed_at_bench": 2}
    assert cmm_gate(month, "helix", 7)["stopped_at_cmm"] == 0
    assert cmm_gate(month, "pitch", 4)["stopped_at_cmm"] == 5


@pytest.mark.parametrize("text", ["helix", "helix=", "helix=12", "overball=6", "helix=six", "=6"])
def test_what_if_argument_names_what_is_expected(text):
    with pytest.raises(ValueError, match="expected CHARACTERISTIC=CLASS.*helix, profile, pitch"):
        parse_what_if(text)


def test_what_if_argument():
    assert parse_what_if(" profile=7") == ("profile", 7)


def test_agreement_interval_holds_the_plants_binomial_error():
    predicted = Tally("plant", None, racks=20_000, passed=10_000, failed=10_000)
    # 250 gear sets: ±1.96 √(0.25/250) = ±6.2 points, widened a little by the Monte Carlo's ±0.7.
    check = agreement(predicted, {"judged": 250, "yield": 0.44})
    lo, hi = check["interval"]
    assert lo == pytest.approx(0.5 - 0.0624, abs=0.002) and hi == pytest.approx(0.5 + 0.0624, abs=0.002)
    assert check["agrees"] is True
    assert agreement(predicted, {"judged": 250, "yield": 0.43})["agrees"] is False
    assert agreement(predicted, {"judged": 0, "yield": None})["agrees"] is None
