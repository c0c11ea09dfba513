"""Per-space values along the stroke (seed §5.1): linear between spaces, NaN outside."""

import numpy as np
import pytest

from rackqc.physics.interpolate import along_stroke

POS = np.array([-10.0, -3.0, 4.0, 11.0])
VAL = np.array([1.0, 5.0, -2.0, 0.5])


def test_at_a_space_it_is_that_space_and_halfway_it_is_the_mean():
    assert np.array_equal(along_stroke(POS, VAL, POS), VAL)          # incl. the last space
    halfway = along_stroke(POS, VAL, (POS[:-1] + POS[1:]) / 2)
    assert np.allclose(halfway, [3.0, 1.5, -0.75])                   # (1+5)/2, (5-2)/2, (-2+0.5)/2
    # a quarter of the way from y_2 = -3 to y_3 = 4: 5 + 0.25 (-2 - 5) = 3.25
    assert along_stroke(POS, VAL, [-3.0 + 0.25 * 7.0]) == pytest.approx([3.25])


def test_outside_the_measured_spaces_is_nan():
    out = along_stroke(POS, VAL, [-10.001, -10.0, 11.0, 11.001, np.nan])
    assert np.isnan(out[[0, 3, 4]]).all()
    assert out[1] == 1.0 and out[2] == 0.5


def test_sets_share_a_stroke_or_have_their_own():
    rng = np.random.default_rng(5)
    n_sets, n_spaces = 4, 25
    pos = (np.arange(n_spaces) - 12) * 6.99 + rng.normal(0, 0.01, (n_sets, n_spaces))
    values = rng.normal(0, 10, (n_sets, n_spaces))
    stroke = np.concatenate([np.linspace(-90, 90, 301), np.linspace(90, -90, 301)])
    shared = along_stroke(pos, values, stroke)
    own = along_stroke(pos, values, np.tile(stroke, (n_sets, 1)))
    assert shared.shape == own.shape == (n_sets, stroke.size)
    for i in range(n_sets):
        # np.interp is an independent reference (it would extrapolate flat; we give NaN)
        ref = np.interp(stroke, pos[i], values[i], left=np.nan, right=np.nan)
        assert np.allclose(shared[i], ref, equal_nan=True, rtol=1e-12, atol=1e-12)
        assert np.array_equal(own[i], shared[i], equal_nan=True)
        assert np.array_equal(along_stroke(pos[i], values[i], stroke), shared[i], equal_nan=True)
    # values per set against one set of positions, and several quantities at once
    common = along_stroke(pos[0], values, stroke)
    assert np.array_equal(common[3], along_stroke(pos[0], values[3], stroke), equal_nan=True)
    both = along_stroke(pos, np.stack([values, -values]), stroke)
    assert both.shape == (2, n_sets, stroke.size)
    assert np.array_equal(both[1], -shared, equal_nan=True)


def test_a_set_with_unusable_positions_is_nan_alone():
    pos = np.vstack([POS, [-10.0, np.nan, 4.0, 11.0]])
    out = along_stroke(pos, np.vstack([VAL, VAL]), [0.0, 5.0])
    assert np.isnan(out[1]).all() and not np.isnan(out[0]).any()


def test_values_must_match_the_spaces():
    with pytest.raises(ValueError):
        along_stroke(POS, VAL[:3], [0.0])
