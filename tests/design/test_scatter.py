"""The fitted scatter holds the plant's own numbers; a class is the ISO 1328-1 tolerance it says."""

from __future__ import annotations

import numpy as np
import pytest

from rackqc.design import scatter
from rackqc.pipeline.quality.deviations import rack_deviations
from rackqc.pipeline.quality.iso1328 import rack_tolerance_tables_um
from rackqc.sample_data.racks import SPACE_SCATTER

from toleranceplant import plant_racks


def test_fit_recovers_the_generators_per_space_scatter(product, racks):
    model = scatter.fit_scatter(product, racks)
    sigma = dict(zip(scatter.KINDS, model.sigma))
    assert sigma["helix_l"] == pytest.approx(SPACE_SCATTER["HELIX"], rel=0.05)
    assert sigma["press_r"] == pytest.approx(SPACE_SCATTER["PRESS"], rel=0.05)
    assert sigma["pitch"] == pytest.approx(SPACE_SCATTER["PITCH"], rel=0.05)
    assert sigma["overball"] == pytest.approx(SPACE_SCATTER["OVERBALL"], rel=0.15)   # damaged spaces widen it
    # A batch tilts both helices together: the flanks' levels are strongly correlated.
    assert model.as_dict()["correlation"]["helix L-R level"] > 0.5


def test_too_few_racks_is_a_message(product, racks):
    few = scatter.RackGeometry(*(getattr(racks, f)[:10] for f in scatter.RackGeometry.__dataclass_fields__))
    with pytest.raises(ValueError, match="10 measured racks.*at least 30"):
        scatter.fit_scatter(product, few)


@pytest.mark.parametrize("empirical", [True, False])
def test_drawn_racks_scatter_like_the_measured_ones(product, racks, empirical):
    """The ISO deviations of drawn racks have the measured racks' distribution (both draws)."""
    model = scatter.fit_scatter(product, racks, empirical)
    drawn = scatter.draw_racks(product, model, scatter.Latent.draw(model, 6000, np.random.default_rng(1)))
    a, b = rack_deviations(product, racks), rack_deviations(product, drawn)
    for name in ("single_pitch_um", "cumulative_pitch_um", "helix_slope_l_um", "profile_slope_r_um"):
        assert np.median(getattr(b, name)) == pytest.approx(np.median(getattr(a, name)), rel=0.08), name


@pytest.mark.parametrize("flank_class", [5, 8])
def test_a_class_holds_its_tolerances_on_the_coverage_share(product, racks, flank_class):
    model = scatter.fit_scatter(product, racks)
    quantiles = scatter.pilot_quantiles_um(product, model)
    scales = scatter.class_scales(product, quantiles, flank_class)
    drawn = scatter.draw_racks(product, model, scatter.Latent.draw(model, 20_000, np.random.default_rng(2)), scales)
    dev, tables = rack_deviations(product, drawn), rack_tolerance_tables_um(product)
    within = np.mean(dev.helix_slope_um <= tables["helix_slope"][flank_class - 1])
    assert within == pytest.approx(scatter.PROCESS_COVERAGE, abs=0.002)
    # Pitch has two tolerances; the tighter one sets the scale, the other holds on more racks.
    fp = np.mean(dev.single_pitch_um <= tables["single_pitch"][flank_class - 1])
    Fp = np.mean(dev.cumulative_pitch_um <= tables["cumulative_pitch"][flank_class - 1])
    assert min(fp, Fp) == pytest.approx(scatter.PROCESS_COVERAGE, abs=0.002) and max(fp, Fp) >= min(fp, Fp)
    # Over-ball has no ISO 1328-1 class: every class keeps the plant's.
    assert "overball" not in scales


def test_perfect_group_is_the_drawing(product, racks):
    model = scatter.fit_scatter(product, racks)
    latent = scatter.Latent.draw(model, 50, np.random.default_rng(3))
    level_gone = scatter.draw_racks(product, model, latent, perfect=frozenset({"helix_l"}))
    both_gone = scatter.draw_racks(product, model, latent, perfect=frozenset({"helix_l", "helix_l_trend"}))
    assert np.allclose(both_gone.helix_l_deg, product.rack.helix_angle_deg)
    # Without its level and scatter, helix L is the rack's trend alone: a straight line through the drawing.
    line = level_gone.helix_l_deg - product.rack.helix_angle_deg
    assert np.allclose(line + line[:, ::-1], 0.0)
    untouched = scatter.draw_racks(product, model, latent)
    assert np.array_equal(level_gone.helix_r_deg, untouched.helix_r_deg)


def test_pitch_of_space_01_stays_zero(product):
    model = scatter.fit_scatter(product, plant_racks(product, 2, 40, seed=5))
    drawn = scatter.draw_racks(product, model, scatter.Latent.draw(model, 30, np.random.default_rng(4)),
                               {"pitch": 3.0})
    assert (drawn.pitch_um[:, 0] == 0).all() and (drawn.pitch_um[:, 1:] != 0).all()
