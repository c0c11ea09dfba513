"""ZEISS CALYPSO table files: ``<stem>_chr.txt`` and its ``<stem>_hdr.txt``.

The characteristics table has the 35 columns CALYPSO exports (``unit`` last,
left out by stations without it), one row per characteristic, tab-separated
with a trailing tab, CRLF, Windows-1252. Tolerances are relative to the
nominal; numbers carry 7 decimals. The header file gives the measurement date
and time; without it the reader falls back on the file time, so both files
get the measurement time as their modification time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from rackqc.sample_data.writers._cmm import Characteristic, RackMeasurement
from rackqc.sample_data.writers._text import fixed, set_mtime, write_lines

CHR_COLUMNS = (
    "planid", "partnb", "id", "type", "idsymbol", "actual", "nominal", "uppertol", "lowertol",
    "deviation", "exceed", "warningLimitCF", "featureid", "featuresigma", "comment", "link",
    "linkmode", "mmc", "useruppertol", "userlowertol", "fftphi", "fftphiunit",
    "zoneroundnessangle", "groupname", "groupname2", "datumAid", "datumBid", "datumCid",
    "natuppertolid", "natlowertolid", "decimalplaces", "featurePosX", "featurePosY",
    "featurePosZ", "unit",
)
HDR_COLUMNS = ("planid", "partnb", "date", "time", "operid", "dmesn")
DECIMALS = 7
ENCODING = "cp1252"
NEWLINE = "\r\n"
_ANGLE_UNITS = ("deg", "°")


def _row(cells: Sequence[str]) -> str:
    # CALYPSO ends every line with a tab.
    return "\t".join(cells) + "\t"


def chr_row(product_id: str, serial: str, c: Characteristic, value: float, unit_column: bool) -> str:
    """One characteristic row, in the column order of :data:`CHR_COLUMNS`."""
    angle = c.unit in _ANGLE_UNITS
    cells = dict.fromkeys(CHR_COLUMNS, "")
    cells |= {
        "planid": product_id, "partnb": serial, "id": c.key,
        "type": "Winkel" if angle else "Abstand", "idsymbol": "angle" if angle else "distance",
        "actual": fixed(value, DECIMALS), "nominal": fixed(c.nominal, DECIMALS),
        "uppertol": "" if c.upper is None else fixed(c.upper - c.nominal, DECIMALS),
        "lowertol": "" if c.lower is None else fixed(c.lower - c.nominal, DECIMALS),
        # CALYPSO rounds the deviation of the unrounded values, not the difference of the rounded ones.
        "deviation": fixed(value - c.nominal, DECIMALS), "decimalplaces": "4", "unit": c.unit,
    }
    columns = CHR_COLUMNS if unit_column else CHR_COLUMNS[:-1]
    return _row([cells[name] for name in columns])


def hdr_path_for(chr_path: str | Path) -> Path:
    chr_path = Path(chr_path)
    if not chr_path.name.endswith("_chr.txt"):
        raise ValueError(f"{chr_path}: a CALYPSO table file name ends with _chr.txt")
    return chr_path.with_name(chr_path.name[: -len("_chr.txt")] + "_hdr.txt")


def write_calypso(chr_path: str | Path, product_id: str, characteristics: Sequence[Characteristic],
                  rack: RackMeasurement, *, unit_column: bool = True, hdr: bool = True,
                  operator_id: str = "", machine_serial: str = "") -> list[Path]:
    """Write the ``_chr.txt`` of one rack (and its ``_hdr.txt`` if ``hdr``); returns the paths written.

    Attributes do not exist in CALYPSO: a rack with a non-zero one cannot be written.
    """
    if any(rack.attribute(i) for i in range(len(rack.values))):
        raise ValueError(f"rack {rack.serial}: CALYPSO files carry no attributes")
    columns = CHR_COLUMNS if unit_column else CHR_COLUMNS[:-1]
    lines = [_row(columns)] + [chr_row(product_id, rack.serial, c, v, unit_column)
                               for c, v in zip(characteristics, rack.values, strict=True)]
    paths = [write_lines(chr_path, lines, ENCODING, NEWLINE)]
    if hdr:
        when = rack.measured_at
        row = (product_id, rack.serial, when.strftime("%Y-%m-%d"), when.strftime("%H:%M:%S"),
               operator_id, machine_serial)
        paths.append(write_lines(hdr_path_for(chr_path), [_row(HDR_COLUMNS), _row(row)], ENCODING, NEWLINE))
    for path in paths:
        set_mtime(path, rack.measured_at)
    return paths
