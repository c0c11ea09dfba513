"""Bench logs as NI TDMS (``docs/formats.md``, "Bench logs / NI TDMS").

Root properties are the header; group ``Bench`` holds one channel per signal,
each with ``unit_string`` and the waveform properties from which time is
built (there is no time channel).
"""

from __future__ import annotations

import io
import math
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
from nptdms import TdmsFile

from rackqc.domain.channels import TDMS_GROUP as GROUP
from rackqc.domain.channels import TDMS_NAMES
from rackqc.domain.errors import ReadError
from rackqc.domain.records import BenchRun
from rackqc.pipeline.ingest.bench_common import finish_run, parse_meta, require_channels

_CANONICAL = {tdms: canonical for canonical, tdms in TDMS_NAMES.items()}

#: Waveform properties each channel carries; time = offset + i * increment (s).
WAVEFORM_PROPERTIES = ("wf_increment", "wf_start_time", "wf_start_offset")

# Segment lead-in: tag, ToC mask, version, next-segment offset, raw-data offset.
_LEAD_IN = 28
_TAG = b"TDSm"
_TOC_BIG_ENDIAN = 1 << 6
_UNCLOSED = 0xFFFF_FFFF_FFFF_FFFF   # next-segment offset a crashed writer leaves


def read_bench_tdms(path: str | Path) -> BenchRun:
    """Read one bench TDMS file into a BenchRun in canonical units.

    Raises ReadError naming the group, channel or property that breaks the
    contract, or saying that the file is not a complete TDMS file.
    """
    path = Path(path)
    # The bytes are read once: the completeness check and npTDMS work on the same buffer. From a
    # buffer npTDMS reads the metadata from the file itself, never from a .tdms_index beside it
    # (a copy that may be stale: the data file is what is stored).
    raw = path.read_bytes()
    # npTDMS reads a truncated file without complaint (it only logs), so
    # completeness is checked first, from the segment lead-ins.
    _check_complete(raw, path)
    try:
        tdms = TdmsFile.read(io.BytesIO(raw))
    except Exception as exc:   # npTDMS raises many types on corrupt bytes
        raise ReadError(path, "file", f"not a complete TDMS file ({exc})",
                        "a TDMS file as NI writes it") from None
    _check_utf8(tdms, path)
    meta, extra = parse_meta(tdms.properties, path, where=lambda key: f"root property '{key}'",
                             block="root properties")
    channels = _bench_channels(tdms, path)
    require_channels(meta.test, ["time", *channels], path, where=f"group '{GROUP}'",
                     label=lambda c: f"channel '{TDMS_NAMES.get(c, c)}'")
    time, increment = _waveform_time(channels, path)
    values = {"time": time} | {c: _samples(ch, path) for c, ch in channels.items()}
    units = {"time": "s"} | {c: _property(ch, "unit_string", path) for c, ch in channels.items()}
    meta = replace(meta, sample_rate_hz=1.0 / increment)
    return finish_run(meta, extra, values, units, path, names=TDMS_NAMES)


def _check_complete(raw: bytes, path: Path) -> None:
    """Raise ReadError unless ``raw`` (the file's bytes) is a whole number of closed TDMS segments.

    Only the 28-byte lead-in of each segment is looked at, so this costs next to
    nothing even for long recordings.
    """
    size = len(raw)
    pos = segment = 0
    while pos < size or segment == 0:
        where = f"segment {segment} at byte {pos}"
        lead_in = raw[pos:pos + _LEAD_IN]
        if len(lead_in) < _LEAD_IN:
            _incomplete(path, where, f"the file ends after {size} bytes, inside the lead-in")
        if lead_in[:4] != _TAG:
            _incomplete(path, where, f"the segment starts with {lead_in[:4]!r}, not {_TAG!r}")
        toc, = struct.unpack_from("<I", lead_in, 4)
        order = ">" if toc & _TOC_BIG_ENDIAN else "<"
        next_offset, = struct.unpack_from(order + "Q", lead_in, 12)
        if next_offset == _UNCLOSED:
            _incomplete(path, where, "the segment was never closed by its writer")
        end = pos + _LEAD_IN + next_offset
        if end > size:
            _incomplete(path, where, f"the file ends after {size} bytes, inside the "
                        f"segment, which ends at byte {end}")
        pos, segment = end, segment + 1


def _check_utf8(tdms: TdmsFile, path: Path) -> None:
    """Raise ReadError for a string property that is not UTF-8, as TDMS requires.

    npTDMS decodes such bytes with U+FFFD in place (it only logs a warning), so a
    corrupted serial would otherwise pass as another serial.
    """
    owners = [("root", tdms)] + [(f"group '{g.name}'", g) for g in tdms.groups()] + [
        (f"channel '{c.name}'", c) for g in tdms.groups() for c in g.channels()]
    for where, owner in owners:
        for key, value in owner.properties.items():
            if "\ufffd" in key or (isinstance(value, str) and "\ufffd" in value):
                raise ReadError(path, f"{where} property {key!r}", "bytes that are not UTF-8 text",
                                "UTF-8 strings, as TDMS writes them")


def _incomplete(path: Path, where: str, problem: str) -> None:
    raise ReadError(path, where, f"not a complete TDMS file: {problem}",
                    "a TDMS file written to the end")


def _bench_channels(tdms: TdmsFile, path: Path) -> dict:
    """Canonical name -> channel of group Bench, in file order."""
    groups = {group.name: group for group in tdms.groups()}
    if GROUP not in groups:
        raise ReadError(path, f"group '{GROUP}'", "missing",
                        f"a group '{GROUP}' (found: {', '.join(groups) or 'none'})")
    channels = {}
    for channel in groups[GROUP].channels():
        if channel.name not in _CANONICAL:
            raise ReadError(path, f"group '{GROUP}', channel '{channel.name}'",
                            "unknown channel", "one of " + ", ".join(TDMS_NAMES.values()))
        channels[_CANONICAL[channel.name]] = channel
    return channels


def _waveform_time(channels: dict, path: Path) -> tuple[np.ndarray, float]:
    """Time (s) shared by all channels, and its increment (s).

    Raises ReadError if the channels differ in length or time axis.
    """
    first, *others = channels.values()
    for channel in channels.values():
        for key in WAVEFORM_PROPERTIES:
            _property(channel, key, path)
    increment = _number(first, "wf_increment", path)
    offset = _number(first, "wf_start_offset", path)
    if not increment > 0:
        raise ReadError(path, f"channel '{first.name}', property 'wf_increment'",
                        f"{increment} s", "a positive sample interval in s")
    for channel in others:
        if len(channel) != len(first):
            raise ReadError(path, f"channel '{channel.name}'",
                            f"{len(channel)} samples, channel '{first.name}' has {len(first)}",
                            "all channels of the same length")
        for key, value in (("wf_increment", increment), ("wf_start_offset", offset)):
            # equal to a millionth of a sample: float noise of the writer only
            if not math.isclose(_number(channel, key, path), value, abs_tol=increment * 1e-6):
                raise ReadError(path, f"channel '{channel.name}', property '{key}'",
                                f"{_number(channel, key, path)}, channel '{first.name}' has "
                                f"{value}", "one time axis for all channels")
    return offset + increment * np.arange(len(first), dtype=np.float64), increment


def _property(channel, key: str, path: Path):
    try:
        return channel.properties[key]
    except KeyError:
        raise ReadError(path, f"channel '{channel.name}'", f"property '{key}' is missing",
                        "unit_string, " + ", ".join(WAVEFORM_PROPERTIES)) from None


def _number(channel, key: str, path: Path) -> float:
    value = _property(channel, key, path)
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if not math.isfinite(number):
        raise ReadError(path, f"channel '{channel.name}', property '{key}'",
                        f"'{value}' is not a finite number", "a number in s")
    return number


def _samples(channel, path: Path) -> np.ndarray:
    try:
        return np.asarray(channel.data, dtype=np.float64)
    except (TypeError, ValueError):
        raise ReadError(path, f"channel '{channel.name}'",
                        f"holds {channel.dtype} data", "numbers") from None
