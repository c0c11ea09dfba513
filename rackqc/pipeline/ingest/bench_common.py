"""What the CSV and TDMS bench readers share: header -> BenchMeta, the channels
each test must record, and turning checked channel arrays into a BenchRun.

The readers only take their format apart; every rule of the contract about the
content (keys, tests, units, finiteness, time, strokes) is applied here, so a
CSV and a TDMS file breaking the same rule get the same message.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Iterable, Mapping
from datetime import datetime
from pathlib import Path

import numpy as np

from rackqc.config import Settings, config_path
from rackqc.domain.channels import BENCH_TESTS, CHANNEL_UNITS, CHANNELS
from rackqc.domain.errors import ReadError
from rackqc.domain.limits import MAX_MAGNITUDE, RATE_TOLERANCE, first_implausible, implausible, implausible_time
from rackqc.domain.records import BenchMeta, BenchRun
from rackqc.pipeline.ingest.strokes import channel_location, sample_location, split_strokes, unwrap_pinion_angle
from rackqc.pipeline.ingest.units import to_canonical

#: Header keys (TDMS root properties) every bench file carries.
REQUIRED_KEYS = ("gear_set_serial", "rack_serial", "pinion_serial", "product",
                 "test", "station", "operator", "start_time")

#: Channels each test records (canonical names; TDMS derives time).
REQUIRED_CHANNELS = {
    "rack_drive": ("time", "rack_position", "pinion_angle", "rack_roll",
                   "yoke_position", "rack_force"),
    "pinion_drive": ("time", "pinion_angle", "pinion_torque", "rack_position"),
}

#: Number of strokes each test may make: a rack_drive goes to +stroke and back;
#: a pinion_drive crosses once and may come back.
STROKE_COUNTS = {"rack_drive": (2,), "pinion_drive": (1, 2)}

#: Fewest samples a run can have and still show a direction.
MIN_SAMPLES = 2

#: Header keys a bench file may carry; absent or empty is None, never an error.
OPTIONAL_KEYS = ("pinion_lot",)

#: Header keys that name things in the store: a serial or product id is a column of 64
#: characters and a gear set's serial names its series folder (rackqc.db.series).
SERIAL_KEYS = ("gear_set_serial", "rack_serial", "pinion_serial", "product")
SERIAL_MAX = 64
_SERIAL = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9_.\-]*")


def parse_meta(header: Mapping[str, object], path: str | Path,
               where: Callable[[str], str], block: str,
               required: Iterable[str] = REQUIRED_KEYS,
               ) -> tuple[BenchMeta, dict[str, str]]:
    """Validate a bench header and split it into BenchMeta and the extra keys.

    Parameters
    ----------
    header : mapping
        Key -> value as the file gives them (values are turned into text).
    path : str or Path
        The file, for error messages.
    where : callable
        Key -> where it stands in the file, e.g. ``"line 5"``.
    block : str
        Where the header is, for keys that are missing.
    required : iterable of str
        Keys that must be present and non-empty.

    Returns
    -------
    meta : BenchMeta
        ``start_time`` naive (an offset, if written, is dropped: the plant
        clock is the reference); ``sample_rate_hz`` in Hz or None.
    extra : dict
        The keys BenchMeta has no field for.
    """
    required = tuple(required)
    text = {key: str(value).strip() for key, value in header.items()}
    for key in required:
        if key not in text:
            raise ReadError(path, block, f"'{key}' is missing",
                            "all of " + ", ".join(required))
        if not text[key]:
            raise ReadError(path, where(key), f"'{key}' is empty", "a value")
    for key in SERIAL_KEYS:
        _check_serial(text[key], key, path, where(key))
    if text["test"] not in BENCH_TESTS:
        raise ReadError(path, where("test"), f"unknown test '{text['test']}'",
                        " or ".join(BENCH_TESTS))
    try:
        start_time = datetime.fromisoformat(text["start_time"]).replace(tzinfo=None)
    except ValueError:
        raise ReadError(path, where("start_time"),
                        f"start_time '{text['start_time']}' is not an ISO 8601 time",
                        "e.g. 2026-11-30T09:00:00") from None
    insane = implausible_time(start_time)
    if insane:
        raise ReadError(path, where("start_time"), *insane)
    rate = None
    if "sample_rate_hz" in text:
        rate = _positive(text["sample_rate_hz"], path, where("sample_rate_hz"),
                         "sample_rate_hz")
    fields = {key: text[key] for key in REQUIRED_KEYS}
    optional = {key: _optional(text.get(key), key, path, where) for key in OPTIONAL_KEYS}
    meta = BenchMeta(**fields | {"start_time": start_time}, sample_rate_hz=rate, **optional)
    extra = {k: v for k, v in text.items() if k not in fields and k not in optional and k != "sample_rate_hz"}
    return meta, extra


def _optional(value: str | None, key: str, path, where: Callable[[str], str]) -> str | None:
    """An optional header value: None when absent or empty; it is a column of the store, so at most SERIAL_MAX."""
    if not value:
        return None
    if len(value) > SERIAL_MAX:
        raise ReadError(path, where(key), f"{key} '{value[:40]}...' has {len(value)} characters",
                        f"at most {SERIAL_MAX} characters, or no '{key}' at all")
    return value


def require_channels(test: str, present: Iterable[str], path: str | Path,
                     where: str, label: Callable[[str], str]) -> None:
    """Raise ReadError unless ``present`` holds every channel ``test`` records.

    ``label`` names a canonical channel the way the file does, e.g.
    ``column 'rack_roll'`` or ``channel 'Rack roll'``.
    """
    present = set(present)
    missing = [c for c in REQUIRED_CHANNELS[test] if c not in present]
    if missing:
        raise ReadError(path, where, "missing " + ", ".join(label(c) for c in missing),
                        f"the channels of a {test} test: "
                        + ", ".join(label(c) for c in REQUIRED_CHANNELS[test]))


def finish_run(meta: BenchMeta, extra: dict[str, str], values: Mapping[str, np.ndarray],
               units: Mapping[str, str], path: str | Path, line_offset: int | None = None,
               names: Mapping[str, str] | None = None) -> BenchRun:
    """Check and convert the channel arrays of one run and assemble its BenchRun.

    Parameters
    ----------
    meta, extra
        From :func:`parse_meta`.
    values : mapping
        Canonical channel name -> samples in the file's unit, all one length,
        including ``time``. Arrays in the canonical unit become columns of the
        frame without a copy: pass arrays nothing else uses.
    units : mapping
        Canonical channel name -> unit the file declares for it.
    path : str or Path
        The file; becomes ``BenchRun.source``.
    line_offset : int or None
        Lines before the first sample in a text file; ``None`` for TDMS
        (see :mod:`rackqc.pipeline.ingest.strokes`).
    names : mapping, optional
        Canonical channel name -> name in the file, for messages; default the
        canonical names.
    """
    names = {channel: channel for channel in values} | dict(names or {})
    n = len(values["time"])
    if n < MIN_SAMPLES:
        where = (channel_location(names["rack_position"], None) if line_offset is None
                 else f"line {line_offset + 1 + n}")
        raise ReadError(path, where, f"the data end after {n} sample(s)",
                        f"at least {MIN_SAMPLES} samples")
    data = {}
    allowed = allowed_units()
    for channel in CHANNEL_UNITS:   # canonical column order
        if channel in values:
            data[channel] = to_canonical(values[channel], units[channel], channel, path,
                                         where=channel_location(names[channel], line_offset), allowed=allowed)
            _check_values(data[channel], path, line_offset, names[channel], channel, units[channel])
    step_s = np.diff(data["time"])
    _check_increasing(data["time"], step_s, path, line_offset, names["time"])
    _check_rate(step_s, meta.sample_rate_hz, path, line_offset, names["time"])
    if "pinion_angle" in data:
        data["pinion_angle"] = unwrap_pinion_angle(data["pinion_angle"])
    stroke, direction = split_strokes(data["rack_position"], path, line_offset,
                                      names["rack_position"])
    strokes = int(stroke[-1]) + 1
    if strokes not in STROKE_COUNTS[meta.test]:
        raise ReadError(path, channel_location(names["rack_position"], line_offset),
                        f"the rack makes {strokes} stroke(s)",
                        f"{' or '.join(map(str, STROKE_COUNTS[meta.test]))} stroke(s) "
                        f"in a {meta.test} test")
    data["stroke"] = stroke
    data["direction"] = direction
    # Read-only arrays (zero-copy views of Arrow memory) would make a read-only
    # frame; the others are the run's own, so they need no copy.
    data = {c: v if v.flags.writeable else v.copy() for c, v in data.items()}
    return BenchRun(meta=meta, columns=data, source=str(path), extra=extra)


def allowed_units() -> dict[str, tuple[str, ...]]:
    """The unit allow-list of rackqc.toml (``Settings.units``), read again only when the file changes.

    Read where the bench file is read, so an edited ``[units]`` counts from the next file on; but
    parsed once per version of the file (path, inode, size, mtime), not once per bench file: loading
    the settings was a tenth of the checks' cost.
    """
    path = config_path()
    try:
        info = path.stat()
        version = (str(path), info.st_ino, info.st_size, info.st_mtime_ns)
    except OSError:
        version = (str(path), None, None, None)           # no file: the defaults
    return _units_of(version)


@functools.lru_cache(maxsize=4)
def _units_of(version: tuple) -> dict[str, tuple[str, ...]]:
    return Settings.load().units


def _check_values(values: np.ndarray, path, line_offset, name: str, channel: str, unit: str) -> None:
    """Every sample finite, plausible and within the bench's range.

    A good channel (nearly every one) costs one minimum and one maximum; only a channel that
    fails is searched again, by the two checks that name the sample and what was expected.
    """
    if values.size == 0:
        return
    limit = CHANNELS[channel].bench_range
    bound = MAX_MAGNITUDE if limit is None else min(limit, MAX_MAGNITUDE)
    if -bound <= values.min() and values.max() <= bound:     # NaN fails both comparisons
        return
    _check_plausible(values, path, line_offset, name, CHANNEL_UNITS[channel])
    _check_bench_range(values, path, line_offset, name, channel, unit)


def _check_plausible(values: np.ndarray, path, line_offset, channel: str, unit: str) -> None:
    i = first_implausible(values)
    if i is not None:
        raise ReadError(path, sample_location(i, line_offset, channel), *implausible(values[i], unit))


def _check_bench_range(values: np.ndarray, path, line_offset, name: str, channel: str, unit: str) -> None:
    """A value beyond the bench's range: the file's unit is not the one it says (inch as mm, m as mm...)."""
    limit = CHANNELS[channel].bench_range
    if limit is None or values.size == 0:
        return
    i = int(np.argmax(np.abs(values)))
    if abs(values[i]) > limit:
        symbol = CHANNELS[channel].symbol
        raise ReadError(path, sample_location(i, line_offset, name),
                        f"{values[i]:g} {symbol} (declared in {unit}) is beyond what a bench measures",
                        f"|{CHANNELS[channel].label}| ≤ {limit:g} {symbol}: is the column's unit right?")


def _check_rate(step_s: np.ndarray, rate_hz: float | None, path, line_offset, name: str) -> None:
    """The header's sample rate against the time column's steps (s): time in ms labelled s differ by 1000."""
    if rate_hz is None:
        return
    measured_hz = 1.0 / float(np.median(step_s))
    if abs(measured_hz - rate_hz) > RATE_TOLERANCE * rate_hz:
        raise ReadError(path, channel_location(name, line_offset),
                        f"the samples are {measured_hz:.6g} Hz apart, the header says sample_rate_hz {rate_hz:g}",
                        f"a time column in s at the header's rate (±{RATE_TOLERANCE:.0%})")


def _check_increasing(time: np.ndarray, step_s: np.ndarray, path, line_offset, channel: str) -> None:
    if step_s.min() <= 0:
        i = int(np.argmax(step_s <= 0)) + 1
        raise ReadError(path, sample_location(i, line_offset, channel),
                        f"time {time[i]:g} s does not follow {time[i - 1]:g} s",
                        "strictly increasing time")


def _check_serial(value: str, key: str, path, where: str) -> None:
    if len(value) > SERIAL_MAX or not _SERIAL.fullmatch(value):
        shown = value if len(value) <= 80 else value[:77] + "..."
        raise ReadError(path, where, f"{key} {shown!r} cannot name a part in the store",
                        f"at most {SERIAL_MAX} letters, digits, '_', '-' or '.', not starting with '.'")


def _positive(text: str, path, where: str, key: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise ReadError(path, where, f"{key} '{text}' is not a positive number",
                        "a positive number")
    return value
