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
        config_file = Path(os.environ.get("RACKQC_CONFIG") or Path.cwd() / CONFIG_FILE)
        file = _read_toml(config_file)

        if data_dir is None:
            data_dir = os.environ.get("RACKQC_DATA") or None
        if data_dir is None and "data_dir" in file:
            data_dir = config_file.parent / file["data_dir"]
        resolved = Path(data_dir if data_dir is not None else DEFAULT_DATA_DIR).expanduser().absolute()

        db = db or os.environ.get("RACKQC_DB") or file.get("db") or f"sqlite:///{resolved / 'rackqc.sqlite'}"
        return cls(data_dir=resolved, db_url=db, characteristics=dict(file.get("characteristics", {})),
                   cmm_uncertainty_table=_uncertainty_table(config_file, file.get("cmm_uncertainty", {})))


def _read_toml(path: Path) -> dict:
    if not path.is_file():
        return {}
    with path.open("rb") as f:
        data = tomllib.load(f)
    unknown = set(data) - {"data_dir", "db", "characteristics", "cmm_uncertainty"}
    if unknown:
        # A typo such as ``data-dir`` would otherwise silently fall back to the default folder.
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)} "
                         "(expected data_dir, db, characteristics, cmm_uncertainty)")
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
