"""The bench's vocabulary: its two tests and the channels they record, in one table.

Every package names a channel, its unit, its plant word and its columns from
here (docs/architecture.md, "One vocabulary"). A channel's ``unit`` is the
store's canonical unit code (ASCII, parsed by pint: ``um``, ``N*m``); its
``symbol`` is the one spelling shown to people, on every page, table and CSV
header (µm, N·m).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class BenchTest(StrEnum):
    """The two end-of-line tests (seed §3; docs/formats.md, "Bench logs")."""

    RACK_DRIVE = "rack_drive"       # a linear drive moves the rack, the pinion turns freely
    PINION_DRIVE = "pinion_drive"   # the input shaft is turned, the rack moves freely

    @property
    def label(self) -> str:
        """'rack drive': the plant's words."""
        return self.value.replace("_", " ")


@dataclass(frozen=True)
class Channel:
    """One bench channel.

    name: the store's column name (``yoke_position``). short: the diagnosis
    report's name (``yoke``). unit: canonical unit code; symbol: as shown.
    label: the plant's word (``yoke travel``). tdms_name: the channel's name in
    an NI TDMS file. free_zero: its zero is arbitrary in each file, so a
    comparison fits one offset per file (docs/formats.md). prediction: the
    field of :class:`rackqc.physics.prediction.Prediction` that predicts it;
    rms_column: its model-error column of the ``predictions`` table.
    resolution: the step values are rounded to for display and export, in
    the canonical unit (about a tenth of a bench's sensor noise). bench_range:
    the largest magnitude an end-of-line bench records, in the canonical unit
    (its sensor's range, with margin): beyond it a file is in another unit than
    it says (an inch stroke labelled mm), not out of tolerance.
    """

    name: str
    short: str
    unit: str
    symbol: str
    label: str
    tdms_name: str | None
    free_zero: bool = False
    prediction: str | None = None
    rms_column: str | None = None
    resolution: float = 1e-3
    bench_range: float | None = None

    def axis_title(self) -> str:
        """'yoke travel (µm)'."""
        return f"{self.label} ({self.symbol})"

    def header(self) -> str:
        """'yoke travel [µm]': a CSV column header."""
        return f"{self.label} [{self.symbol}]"


#: Every channel, in the order a bench file lists them.
CHANNELS: dict[str, Channel] = {c.name: c for c in (
    Channel("time", "time", "s", "s", "time", None, resolution=1e-3),
    Channel("rack_position", "position", "mm", "mm", "rack position", "Rack position", resolution=1e-3,
            bench_range=500.0),
    Channel("pinion_angle", "angle", "deg", "deg", "pinion angle", "Pinion angle", free_zero=True, resolution=1e-3,
            bench_range=36_000.0),
    Channel("rack_roll", "roll", "deg", "deg", "rack roll", "Rack roll", free_zero=True,
            prediction="rack_roll_deg", rms_column="roll_rms_deg", resolution=1e-5, bench_range=10.0),
    Channel("yoke_position", "yoke", "um", "µm", "yoke travel", "Yoke position", free_zero=True,
            prediction="yoke_position_um", rms_column="yoke_rms_um", resolution=0.01, bench_range=10_000.0),
    Channel("rack_force", "force", "N", "N", "rack force", "Rack force",
            prediction="rack_force_N", rms_column="force_rms_N", resolution=0.01, bench_range=50_000.0),
    Channel("pinion_torque", "torque", "N*m", "N·m", "pinion torque", "Pinion torque",
            prediction="pinion_torque_Nm", rms_column="torque_rms_Nm", resolution=1e-4, bench_range=500.0),
)}

#: The channels a model predicts, in the order every report and prediction file lists them.
PREDICTED: tuple[str, ...] = ("yoke_position", "rack_roll", "rack_force", "pinion_torque")
#: Channels whose zero is arbitrary per file (one fitted offset per file and channel).
FREE_ZERO: tuple[str, ...] = tuple(n for n in PREDICTED if CHANNELS[n].free_zero)
#: The bench tests, for checks such as ``test in BENCH_TESTS``.
BENCH_TESTS: tuple[BenchTest, ...] = tuple(BenchTest)
#: What each test records besides time (docs/formats.md, "Bench logs").
RECORDED: dict[BenchTest, tuple[str, ...]] = {
    BenchTest.RACK_DRIVE: ("rack_position", "pinion_angle", "rack_roll", "yoke_position", "rack_force"),
    BenchTest.PINION_DRIVE: ("pinion_angle", "pinion_torque", "rack_position"),
}
#: Canonical channel name -> canonical unit code.
CHANNEL_UNITS: dict[str, str] = {n: c.unit for n, c in CHANNELS.items()}
#: Canonical channel name -> the diagnosis report's short name, and back.
SHORT_NAMES: dict[str, str] = {n: CHANNELS[n].short for n in PREDICTED}
BY_SHORT: dict[str, Channel] = {c.short: c for c in CHANNELS.values()}

#: The TDMS group every bench file keeps its channels in.
TDMS_GROUP = "Bench"
#: Canonical channel name -> TDMS channel name.
TDMS_NAMES: dict[str, str] = {n: c.tdms_name for n, c in CHANNELS.items() if c.tdms_name}

#: Unit code -> the one spelling shown to people.
SYMBOLS: dict[str, str] = {"um": "µm", "µm": "µm", "mm": "mm", "deg": "deg", "°": "deg", "N": "N", "N*m": "N·m",
                           "Nm": "N·m", "N·m": "N·m", "s": "s"}

#: The source of the measured series in a frame of series (``measured:rack_roll``).
MEASURED = "measured"


def channel(name: str) -> Channel:
    """The channel of a canonical or short name ('yoke_position' or 'yoke'); KeyError if neither."""
    return CHANNELS[name] if name in CHANNELS else BY_SHORT[name]


def symbol(unit: str) -> str:
    """The displayed spelling of a unit code: 'um' -> 'µm', 'N*m' -> 'N·m'; others as given."""
    return SYMBOLS.get(unit, unit)


def series_column(source: str, channel_name: str) -> str:
    """The column of one source's series in a wide frame: 'analytical:rack_roll'."""
    return f"{source}:{channel_name}"


# --- display names of what is not a bench channel (appended: the CMM characteristics, the checks) ---

@dataclass(frozen=True)
class Quantity:
    """Something shown to people that is not a bench channel: a CMM characteristic or a check.

    name: the store's code (``HELIX_L``, ``yoke_clearance``); label: the plant's word;
    unit: the store's unit code; resolution: the display and export step, in that unit.
    """

    name: str
    label: str
    unit: str
    resolution: float = 1e-3

    @property
    def symbol(self) -> str:
        return symbol(self.unit)

    def axis_title(self) -> str:
        """'helix angle L (deg)'."""
        return f"{self.label} ({self.symbol})" if self.symbol else self.label

    def header(self) -> str:
        """'helix angle L [deg]': a CSV column header."""
        return f"{self.label} [{self.symbol}]" if self.symbol else self.label


#: CMM characteristic kinds of a rack report (docs/formats.md, "CMM reports"), in the order pages draw
#: them. Angles in deg to 1e-4 (a CMM reports 0.001°), lengths in µm to 0.1 µm.
CMM_CHARACTERISTICS: dict[str, Quantity] = {q.name: q for q in (
    Quantity("HELIX_L", "helix angle L", "deg", 1e-4),
    Quantity("HELIX_R", "helix angle R", "deg", 1e-4),
    Quantity("PRESS_L", "pressure angle L", "deg", 1e-4),
    Quantity("PRESS_R", "pressure angle R", "deg", 1e-4),
    Quantity("PITCH", "single pitch deviation", "um", 0.1),
    Quantity("OVERBALL", "over-ball size", "mm", 1e-4),
)}

#: The quality stage's checks (rackqc.pipeline.quality.flags, docs/quality.md) as people read them.
CHECKS: dict[str, Quantity] = {q.name: q for q in (
    Quantity("yoke_clearance", "yoke travel peak-to-peak", "um", 0.1),
    Quantity("rack_force", "rack force", "N", 0.1),
    Quantity("pinion_torque", "pinion torque", "N*m", 0.001),
    Quantity("rack_roll", "rack roll peak-to-peak", "deg", 1e-4),
    Quantity("iso1328_grade", "ISO 1328-1 class", "class", 1.0),
)}
SYMBOLS["class"] = ""


def quantity(name: str) -> Channel | Quantity:
    """The channel, CMM characteristic or check of a code name; KeyError if none."""
    for table in (CHANNELS, CMM_CHARACTERISTICS, CHECKS):
        if name in table:
            return table[name]
    return BY_SHORT[name]


def rounded(value: float, resolution: float) -> float:
    """``value`` to the nearest multiple of ``resolution``, without float noise (0.0132, never
    0.013200000000000003): rounded to the resolution's decimals after the step. NaN stays NaN."""
    if not math.isfinite(value):
        return value
    decimals = max(0, -math.floor(math.log10(resolution))) if resolution > 0 else 6
    return round(round(value / resolution) * resolution, decimals)


def shown(value: float | None, resolution: float) -> str:
    """``value`` as text at ``resolution`` ('40.78'), '—' for None or NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    decimals = max(0, -math.floor(math.log10(resolution))) if resolution > 0 else 6
    return f"{rounded(float(value), resolution):.{decimals}f}"


def compound_symbol(unit: str) -> str:
    """:func:`symbol` of each part of a compound unit code: 'um/s' -> 'µm/s', 'N*m/deg' -> 'N·m/deg'."""
    return "/".join(symbol(part) for part in unit.split("/"))


def align_free_zero(measured: Mapping[str, np.ndarray], predicted: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``predicted`` with each :data:`FREE_ZERO` channel shifted by one constant (the mean of
    measured − predicted, in the channel's unit) onto the measurement: a file's zero of yoke
    travel and rack roll is arbitrary, so only the shape of a prediction is compared."""
    out = dict(predicted)
    for name in FREE_ZERO:
        if name in measured and name in predicted:
            diff = np.asarray(measured[name], float) - np.asarray(predicted[name], float)
            if np.isfinite(diff).any():
                out[name] = np.asarray(predicted[name], float) + float(np.nanmean(diff))
    return out


#: What a diagnosis finding no effect explains is about (its ``domain``, rackqc.pipeline.diagnose), in
#: the plant's words: the line a person reads starts with these, then the finding's own description.
FINDING_DOMAINS = {
    "model_form": "the model's shape is off",
    "space_scatter": "scatter from tooth space to tooth space beyond what the CMM's uncertainty explains",
    "coloured_noise": "slowly correlated (coloured) sensor noise, not an effect",
    "tooth_space": "a pattern tooth space by tooth space that no known effect explains",
    "periodic_position": "a periodic pattern along the rack that no known effect explains",
    "position": "a smooth shape along the rack that no known effect explains",
}


def finding_words(domain: str | None) -> str:
    """The plant's words for a finding's ``domain`` (:data:`FINDING_DOMAINS`; an unknown one as itself)."""
    named = (domain or "unnamed").replace("_", " ")
    return FINDING_DOMAINS.get(domain or "", f"a structure no known effect explains ({named})")
