"""Stroke structure of a bench run, shared by the CSV and TDMS readers.

A rack_drive moves the rack from -stroke to +stroke and back (two strokes); a
pinion_drive moves it once across (one stroke, possibly a return). Within a
stroke the rack position is monotonic; it reverses only at the turning point.

Places in a file are named the same way by both readers: a text file by its
1-based line number, a TDMS file by channel name and 0-based sample index.
``line_offset`` is the number of lines before the first sample (``None`` for
TDMS), so sample ``i`` stands on line ``line_offset + 1 + i`` and the row of
column names on line ``line_offset``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rackqc.domain.errors import ReadError

#: Largest backward step (mm) of the rack position still taken as noise, not
#: as a reversal.
REVERSAL_TOLERANCE_MM = 1e-3

#: Degrees per pinion revolution, the period at which single-turn encoders wrap.
TURN_DEG = 360.0


def sample_location(index: int, line_offset: int | None, channel: str) -> str:
    """Where sample ``index`` of ``channel`` stands in the file."""
    if line_offset is None:
        return f"channel '{channel}', sample {index}"
    return f"line {line_offset + 1 + index}, column '{channel}'"


def channel_location(channel: str, line_offset: int | None) -> str:
    """Where ``channel`` is declared in the file (its column name or channel)."""
    if line_offset is None:
        return f"channel '{channel}'"
    return f"line {line_offset}, column '{channel}'"


def unwrap_pinion_angle(deg) -> np.ndarray:
    """Pinion angle (deg) counting on over several turns.

    Single-turn encoders wrap at 360 deg; removing every jump of more than half
    a turn between samples makes them count on like multi-turn encoders, whose
    readings come back unchanged (no sample-to-sample step is that large at
    bench speeds). Same result as ``np.unwrap(deg, period=360)`` at a third of
    its cost, which matters next to the parser.
    """
    deg = np.asarray(deg, dtype=np.float64)
    step = np.diff(deg)
    if step.size == 0 or max(step.max(), -step.min()) < TURN_DEG / 2:
        return deg
    turns = np.round(step / TURN_DEG)   # whole turns jumped between samples
    return deg - TURN_DEG * np.concatenate(([0.0], np.cumsum(turns)))


def split_strokes(rack_position, path: str | Path, line_offset: int | None = None,
                  channel: str = "Rack position") -> tuple[np.ndarray, np.ndarray]:
    """Label each sample with its stroke and direction.

    Parameters
    ----------
    rack_position : array-like of float
        Rack position in mm, in time order, at least two samples.
    path : str or Path
        The file, for error messages.
    line_offset : int or None
        Lines before the first sample in a text file; ``None`` for TDMS.
    channel : str
        Name of the rack-position column or channel in the file.

    Returns
    -------
    stroke : numpy.ndarray of int64
        0 for the first stroke, 1 for the return (if any).
    direction : numpy.ndarray of int64
        +1 while the rack position grows, -1 while it falls.

    Raises
    ------
    ReadError
        If the rack does not move, or its position reverses (by more than
        ``REVERSAL_TOLERANCE_MM``) anywhere but at the one turning point.
    """
    pos = np.asarray(rack_position, dtype=np.float64)
    n = pos.size
    tol = REVERSAL_TOLERANCE_MM
    rise, fall = pos.max() - pos[0], pos[0] - pos.min()
    if max(rise, fall) <= tol:
        raise ReadError(path, channel_location(channel, line_offset),
                        "the rack position does not change", "a rack moving over its stroke")
    first = 1 if rise >= fall else -1
    # The turning point is the far end of the first stroke; argmax (argmin) takes the
    # first of repeated samples there, so the repeats after it (the drive
    # already reversing, see the force) start the return stroke.
    turn = int(np.argmax(pos) if first > 0 else np.argmin(pos))
    step = np.diff(pos)
    if first < 0:
        np.negative(step, out=step)   # > 0: moving the way of the first stroke
    out, back = step[:turn], step[turn:]
    if out.min(initial=0.0) < -tol or back.max(initial=0.0) > tol:
        against = np.concatenate([out < -tol, back > tol])
        # the sample the reversing step arrives at
        i = _misplaced_reversal(pos, fallback=int(np.argmax(against)) + 1)
        raise ReadError(path, sample_location(i, line_offset, channel),
                        f"rack position goes from {pos[i - 1]:.4f} mm to {pos[i]:.4f} mm, "
                        "a reversal that is not the turning point",
                        "a monotonic rack position within a stroke")
    stroke = np.zeros(n, dtype=np.int64)
    direction = np.full(n, first, dtype=np.int64)
    if back.min(initial=0.0) < -tol:   # the rack comes back: a second stroke
        stroke[turn + 1:] = 1
        direction[turn + 1:] = -first
    return stroke, direction

def _misplaced_reversal(pos: np.ndarray, fallback: int) -> int:
    """Sample to blame in a rack position that reverses more than once.

    The far end of the record (used to find the turning point) can be a
    glitch; then the real turning point would be blamed. So among the runs of
    movement, the turning point is taken as the reversal with the longest run
    on its shorter side, and the earliest other reversal is blamed. With a
    single reversal the record has no runs to weigh and ``fallback`` is kept.
    """
    step = np.diff(pos)
    moving = np.flatnonzero(np.abs(step) > REVERSAL_TOLERANCE_MM)
    sign = np.sign(step[moving])
    starts = np.flatnonzero(sign[1:] != sign[:-1]) + 1   # runs after the first
    if starts.size < 2:
        return fallback
    length = np.diff(np.concatenate(([0], starts, [moving.size])))
    turn = int(np.argmax(np.minimum(length[:-1], length[1:])))
    other = np.delete(starts, turn)[0]
    return int(moving[other]) + 1
