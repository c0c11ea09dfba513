"""Stroke split and pinion-angle unwrapping, on synthetic signals."""

import numpy as np
import pytest

from rackqc.domain.errors import ReadError
from rackqc.pipeline.ingest.strokes import split_strokes, unwrap_pinion_angle


def rack_drive_position():
    """-75 -> +75 -> -75 mm in 0.05 mm steps, the far end sampled twice."""
    up = np.linspace(-75.0, 75.0, 3001)
    return np.concatenate([up, up[::-1]])


def test_rack_drive_has_two_strokes_and_the_repeat_starts_the_return():
    pos = rack_drive_position()
    stroke, direction = split_strokes(pos, "x.csv", 10)
    assert stroke.dtype == np.int64 and direction.dtype == np.int64
    np.testing.assert_array_equal(stroke, np.repeat([0, 1], 3001))
    np.testing.assert_array_equal(direction, np.repeat([1, -1], 3001))
    # turning point: the last sample of stroke 0 is the first 75.0
    assert pos[stroke == 0][-1] == 75.0 and pos[stroke == 1][0] == 75.0


def test_first_stroke_falling():
    stroke, direction = split_strokes(-rack_drive_position(), "x.csv", 10)
    assert direction[0] == -1 and direction[-1] == 1
    assert stroke.max() == 1


def test_single_stroke():
    pos = np.linspace(-75, 75, 3678)
    stroke, direction = split_strokes(pos, "x.csv", 10)
    assert not stroke.any()
    assert (direction == 1).all()


def test_ties_and_noise_below_tolerance_are_fine():
    pos = np.repeat(np.linspace(-10, 10, 201), 2)
    pos[50] -= 0.0005    # 0.5 µm back
    stroke, _ = split_strokes(pos, "x.csv", 10)
    assert not stroke.any()


def test_repeats_at_the_end_do_not_make_a_stroke():
    pos = np.concatenate([np.linspace(-75, 75, 100), [75.0, 75.0]])
    stroke, direction = split_strokes(pos, "x.csv", 10)
    assert not stroke.any() and (direction == 1).all()


def test_reversal_in_a_stroke_names_the_line():
    pos = rack_drive_position()
    pos[[500, 501]] = pos[[501, 500]]
    with pytest.raises(ReadError) as err:
        split_strokes(pos, "/in/run.csv", 10, "rack_position")
    text = str(err.value)
    assert "/in/run.csv: line 512, column 'rack_position'" in text   # sample 501
    assert "monotonic rack position within a stroke" in text


def test_reversal_on_the_return_stroke_names_the_sample():
    pos = rack_drive_position()
    pos[4500] += 0.2
    with pytest.raises(ReadError) as err:
        split_strokes(pos, "run.tdms", None)
    assert "channel 'Rack position', sample 4500" in str(err.value)


def test_a_third_stroke_is_a_reversal():
    pos = np.concatenate([rack_drive_position(), np.linspace(-75, 0, 100)[1:]])
    with pytest.raises(ReadError, match=r"sample 6002"):
        split_strokes(pos, "run.tdms", None)


def test_reversal_right_at_the_start_is_located_there():
    pos = np.linspace(-75, 75, 100)
    pos[1] = -75.01
    with pytest.raises(ReadError, match=r"line 12,"):
        split_strokes(pos, "run.csv", 10)


def test_standing_rack_is_an_error():
    with pytest.raises(ReadError, match="does not change"):
        split_strokes(np.zeros(50), "run.csv", 10)


def test_unwrap_single_turn_encoder():
    true = np.linspace(80.0, 1180.0, 6000)
    wrapped = true % 360
    back = np.concatenate([true, true[::-1]]) % 360
    np.testing.assert_allclose(unwrap_pinion_angle(wrapped), true, atol=1e-9)
    out = unwrap_pinion_angle(back)
    assert np.abs(np.diff(out)).max() < 1
    np.testing.assert_allclose(out, np.unwrap(back, period=360), atol=1e-9)


def test_multi_turn_encoder_left_alone():
    counted = np.linspace(0.0, 1103.1, 3678)
    np.testing.assert_array_equal(unwrap_pinion_angle(counted), counted)


def test_glitch_beyond_the_far_end_is_blamed():
    pos = rack_drive_position()
    pos[4000] = 80.0     # on the return stroke, past +75 mm
    with pytest.raises(ReadError, match=r"sample 4000: rack position goes from .* to 80.0000 mm"):
        split_strokes(pos, "run.tdms", None)
