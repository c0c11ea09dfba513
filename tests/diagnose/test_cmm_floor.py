"""Issue 13, part 1: the rack-measurement floor from the CMM's stated uncertainty.

Graded against the generator's truth: its CMMs scatter by U/2 of rackqc.config.CMM_UNCERTAINTY
(rackqc.sample_data.racks.CMM_SCATTER), so the σ_s the uncertainty explains is what the run must
show on a plant without model error, and a bench whose model differs (the engagement shape) must
show per-space scatter far beyond it — reported, not folded into the floor.
"""

from __future__ import annotations

import numpy as np
import pytest

from rackqc.config import CMM_UNCERTAINTY, Settings
from rackqc.pipeline.diagnose import diagnose
from rackqc.pipeline.diagnose.cmm import expected_space_sigma
from rackqc.sample_data.racks import CMM_SCATTER

N_SETS = 6


def test_the_defaults_are_the_sample_plants_cmm_at_k_2():
    assert {k: CMM_UNCERTAINTY[k] / 2 for k in CMM_UNCERTAINTY} == pytest.approx(
        {k: CMM_SCATTER[k] for k in CMM_UNCERTAINTY})


def test_uncertainty_is_overridable_per_cmm_in_rackqc_toml(tmp_path, monkeypatch):
    (tmp_path / "rackqc.toml").write_text('[cmm_uncertainty]\nPITCH = 1.2\n[cmm_uncertainty.CMM-03]\nHELIX = 0.004\n')
    monkeypatch.chdir(tmp_path)
    settings = Settings.load()
    assert settings.cmm_uncertainty("CMM-01") == CMM_UNCERTAINTY | {"PITCH": 1.2}
    assert settings.cmm_uncertainty("CMM-03") == CMM_UNCERTAINTY | {"PITCH": 1.2, "HELIX": 0.004}
    (tmp_path / "rackqc.toml").write_text('[cmm_uncertainty]\nPICH = 1.2\n')
    with pytest.raises(ValueError, match="PICH: unknown characteristic kind"):
        Settings.load()


def test_a_twice_larger_uncertainty_doubles_the_expected_floor(plant_cases):
    case = plant_cases((), N_SETS)[0]
    one = expected_space_sigma(case.product, case.rack)
    two = expected_space_sigma(case.product, case.rack, {k: 2 * u for k, u in CMM_UNCERTAINTY.items()})
    # Within 5 %: the central difference spans ±σ, and the model is mildly nonlinear over that;
    # over 72 generated racks (seeds 100-111) the ratio was off 2 by at most 3.2 %, by more than 2 %
    # in 4 % of the channels, so the 2 % this asserted before failed about one fresh run in twelve.
    assert two == pytest.approx({c: 2 * v for c, v in one.items()}, rel=0.05)


def test_the_runs_floor_is_what_the_cmm_explains_on_clean_gear_sets(plant_cases):
    """σ_s of the run within ±20 % of the CMM's on average, the floor within ±20 % of the truth's
    (sensor σ of the station, CMM σ propagated), and no excess reported on a bench without model error.

    One designed exception (floor.py): a run whose σ_s is significantly *below* the CMM's (χ²₁ 0.1 %)
    keeps its own, and its floor is then what that run shows. It happens on clean plants by chance,
    about one channel in a thousand by design (seed 1670828116 of session 4236025613: a yoke's σ_s
    0.55 µm against the CMM's 1.02, its floor 0.634 µm on a residual of 0.626 µm), so such a channel
    is graded against its own residual, within the same ±20 % (session 2407295537: a roll floor
    1.14× its residual, σ_s 0.0011° against the CMM's 0.0022°), and the test counts it (below).
    """
    cases = plant_cases((), N_SETS)
    ratios, kept_own, excess = [], [], []
    for case in cases:
        d = diagnose(case.run, case.product, case.rack, case.prediction())
        sigma = case.truth["noise"]
        for c in d.channels:
            if c.channel not in ("yoke_position", "rack_roll"):
                continue
            ratios.append(c.space_noise_run / c.space_noise_cmm)
            if c.space_noise < c.space_noise_cmm:
                kept_own.append(f"{case.label()} {c}")
                assert c.noise_floor == pytest.approx(c.rms_residual, rel=0.2), kept_own[-1]
                continue
            true_floor = np.sqrt(sigma[c.channel] ** 2 + c.space_noise_cmm ** 2 * (2 / 3))
            assert c.noise_floor == pytest.approx(true_floor, rel=0.2), f"{case.label()} {c}"
        excess += [f"{case.label()}: {u}" for u in d.unexplained if u.domain == "space_scatter"]
    # Either way, at the χ²₁ 0.1 % point, a channel of 12 by chance; that session had one of each
    # (its GS26-00005 roll read 1.6× at χ² 13.1). None of either in 478 channels of 40 clean plants
    # (2026-12-21), so at most 0.6 % a channel (95 %): three in a plant's 12 would be a fault.
    assert len(kept_own) + len(excess) <= 2, kept_own + excess
    assert np.mean(ratios) == pytest.approx(1.0, rel=0.2), ratios


def test_per_space_structure_beyond_the_cmm_is_reported_not_folded_into_the_floor(plant_cases):
    """The multibody model as the baseline of a bench that follows the analytical one: its within-space
    shape differs, and the floor once ran off to 75-140 µm on a 9 µm residual (REML with σ_s → ∞). Now
    the floor stays the truth's, below the residual, and the per-space excess is reported in words."""
    from rackqc.physics.multibody import MultibodyModel

    for case in plant_cases((), N_SETS)[:2]:
        baseline = MultibodyModel(case.product).predict(case.rack, case.run.kinematics, drive="rack_drive")
        d = diagnose(case.run, case.product, case.rack, baseline, model="multibody")
        for c in d.channels:
            if c.channel not in ("yoke_position", "rack_roll"):
                continue
            true_floor = np.sqrt(case.truth["noise"][c.channel] ** 2 + c.space_noise_cmm ** 2 * (2 / 3))
            assert c.noise_floor == pytest.approx(true_floor, rel=0.2), f"{case.label()}: {c}"
            assert c.noise_floor < c.rms_residual, f"{case.label()}: {c}"
        found = [u for u in d.unexplained if u.domain == "space_scatter" and u.channel == "yoke_position"]
        assert found and found[0].detail["ratio"] > 2, f"{case.label()}: {d.unexplained}"
        assert "what the CMM's uncertainty explains" in found[0].description
