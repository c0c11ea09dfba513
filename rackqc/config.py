"""Where rackqc keeps its data: the one place that decides it.

Precedence, highest first: explicit arguments (CLI flags), the environment
(``RACKQC_DATA``, ``RACKQC_DB``), ``rackqc.toml`` in the current folder (or the file
``RACKQC_CONFIG`` names), defaults.
A relative ``data_dir`` in ``rackqc.toml`` is relative to that file, so the
same file works from wherever it is read.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

CONFIG_FILE = "rackqc.toml"
DEFAULT_DATA_DIR = "rackqc-data"
#: Expanded uncertainty U (k = 2) of a production gear CMM per characteristic kind, in the
#: contract's units: HELIX and PRESS deg, PITCH µm, OVERBALL mm. About what a gear-measuring CMM
#: of the ZEISS/Klingelnberg class states for a module-2 rack (MPE-based, probing and scanning
#: combined); the sample plant's CMMs scatter by U/2 (rackqc.sample_data.racks.CMM_SCATTER).
#: Overridden in rackqc.toml, for every CMM or per CMM name (the report's machine):
#: ``[cmm_uncertainty] PITCH = 1.0`` and ``[cmm_uncertainty.CMM-03] HELIX = 0.003``.
CMM_UNCERTAINTY = {"HELIX": 0.002, "PRESS": 0.012, "PITCH": 0.8, "OVERBALL": 0.0016}
#: Seconds a file must stay unmodified before it is ingested: a station's slowest write of one
#: file pauses well under this, and the night is hours long. ``RACKQC_SETTLE_S=0`` for tests.
DEFAULT_SETTLE_S = 5.0
#: What the ingester does with a symbolic link in the inbox: refuse it unread, or copy its bytes in.
SYMLINK_POLICIES = ("refuse", "copy")
#: Unit spellings the bench readers accept, per canonical unit code (rackqc.domain.channels): pint
#: knows any unit of the right dimension (inch, furlong), so an allow-list keeps a file in a unit
#: no plant bench writes from being converted silently. ``[units]`` in rackqc.toml adds spellings.
DEFAULT_UNITS: dict[str, tuple[str, ...]] = {
    "s": ("s", "ms"),
    "mm": ("mm", "m"),
    "deg": ("deg", "°", "rad", "arcmin", "mrad"),
    "um": ("um", "µm", "μm", "mm"),      # the micro sign and the Greek mu look alike
    "N": ("N", "kN"),
    "N*m": ("N*m", "Nm", "N·m"),
}
_KEYS = ("data_dir", "db", "characteristics", "cmm_uncertainty", "settle_s", "symlinks", "units")


@dataclass(frozen=True)
class Settings:
    data_dir: Path
    db_url: str
    #: The plant's characteristic names -> contract keys (``[characteristics]`` of rackqc.toml).
    characteristics: dict[str, str] = field(default_factory=dict)
    #: ``[cmm_uncertainty]`` of rackqc.toml: kind -> U, and CMM name -> {kind -> U} (see CMM_UNCERTAINTY).
    cmm_uncertainty_table: dict = field(default_factory=dict)

    def cmm_uncertainty(self, machine: str | None = None) -> dict[str, float]:
        """U (k = 2) per characteristic kind of the CMM ``machine``: defaults, the file's, the machine's."""
        return cmm_uncertainty_of(self.cmm_uncertainty_table, machine)
    #: Seconds a file must be unmodified before it is ingested (``settle_s``, ``RACKQC_SETTLE_S``).
    settle_s: float = DEFAULT_SETTLE_S
    #: ``refuse`` (default) or ``copy``: what a symbolic link in the inbox becomes (``symlinks``).
    symlinks: str = "refuse"
    #: Canonical unit code -> the spellings a bench file may declare (:data:`DEFAULT_UNITS` and ``[units]``).
    units: dict[str, tuple[str, ...]] = field(default_factory=lambda: dict(DEFAULT_UNITS))

    @property
    def series_root(self) -> Path:
        """Root of the Parquet time-series store (``rackqc.db.series.SeriesStore``)."""
        return self.data_dir / "series"

    @property
    def archive_dir(self) -> Path:
        """Where ingested plant files are kept."""
        return self.data_dir / "archive"

    @property
    def quarantine_dir(self) -> Path:
        """Where plant files that could not be ingested wait, with their error beside them."""
        return self.data_dir / "quarantine"

    @classmethod
    def load(cls, data_dir: str | Path | None = None, db: str | None = None) -> Settings:
        config_file = config_path()
        file = _read_toml(config_file)

        if data_dir is None:
            data_dir = os.environ.get("RACKQC_DATA") or None
        if data_dir is None and "data_dir" in file:
            data_dir = config_file.parent / file["data_dir"]
        resolved = Path(data_dir if data_dir is not None else DEFAULT_DATA_DIR).expanduser().absolute()

        db = db or os.environ.get("RACKQC_DB") or file.get("db") or f"sqlite:///{resolved / 'rackqc.sqlite'}"
        settle = os.environ.get("RACKQC_SETTLE_S") or file.get("settle_s", DEFAULT_SETTLE_S)
        return cls(data_dir=resolved, db_url=db, characteristics=dict(file.get("characteristics", {})),
                   settle_s=_settle_s(settle, config_file), symlinks=_symlinks(file.get("symlinks", "refuse"),
                                                                              config_file),
                   units=_units(file.get("units", {}), config_file),
                   cmm_uncertainty_table=_uncertainty_table(config_file, file.get("cmm_uncertainty", {})))


def config_path() -> Path:
    """The configuration file :meth:`Settings.load` reads: ``RACKQC_CONFIG``, else ``rackqc.toml`` here."""
    return Path(os.environ.get("RACKQC_CONFIG") or Path.cwd() / CONFIG_FILE)


def _settle_s(value, source: Path) -> float:
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        seconds = -1.0
    if not seconds >= 0:
        raise ValueError(f"{source} or RACKQC_SETTLE_S: settle_s {value!r} (expected seconds, a number >= 0)")
    return seconds


def _units(extra, source: Path) -> dict[str, tuple[str, ...]]:
    """The default allow-list with the spellings of ``[units]`` added (``mm = ["in"]``)."""
    if not isinstance(extra, dict) or not all(
            key in DEFAULT_UNITS and isinstance(v, list) and all(isinstance(u, str) for u in v)
            for key, v in extra.items()):
        raise ValueError(f"{source}: [units] {extra!r} (expected a list of unit spellings per canonical unit, "
                         f"e.g. mm = [\"in\"]; canonical units: {', '.join(DEFAULT_UNITS)})")
    return {unit: spellings + tuple(extra.get(unit, ())) for unit, spellings in DEFAULT_UNITS.items()}


def _symlinks(value, source: Path) -> str:
    if value not in SYMLINK_POLICIES:
        raise ValueError(f"{source}: symlinks {value!r} (expected one of {', '.join(SYMLINK_POLICIES)})")
    return value


def _read_toml(path: Path) -> dict:
    if not path.is_file():
        return {}
    with path.open("rb") as f:
        data = tomllib.load(f)
    unknown = set(data) - set(_KEYS)
    if unknown:
        # A typo such as ``data-dir`` would otherwise silently fall back to the default folder.
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)} (expected {', '.join(_KEYS)})")
    return data


def _uncertainty_table(path: Path, table: dict) -> dict:
    """``[cmm_uncertainty]`` checked: known kinds, positive numbers, one level of CMM names."""
    def check(values: dict, where: str) -> None:
        for kind, value in values.items():
            if kind not in CMM_UNCERTAINTY:
                raise ValueError(f"{path}: [{where}] {kind}: unknown characteristic kind "
                                 f"(expected {', '.join(CMM_UNCERTAINTY)})")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ValueError(f"{path}: [{where}] {kind} = {value!r}: expected a positive number "
                                 "(U, k = 2, in deg, µm or mm)")

    check({k: v for k, v in table.items() if not isinstance(v, dict)}, "cmm_uncertainty")
    for machine, values in table.items():
        if isinstance(values, dict):
            check(values, f"cmm_uncertainty.{machine}")
    return table


def cmm_uncertainty_of(table: dict, machine: str | None = None) -> dict[str, float]:
    """U (k = 2) per characteristic kind of the CMM ``machine`` from a ``[cmm_uncertainty]`` table:
    the defaults (:data:`CMM_UNCERTAINTY`), then the table's general entries, then the machine's own."""
    general = {k: float(v) for k, v in table.items() if not isinstance(v, dict)}
    own = table.get(machine, {}) if machine else {}
    return CMM_UNCERTAINTY | general | {k: float(v) for k, v in own.items()}
