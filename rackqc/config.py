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
#: Seconds a file must stay unmodified before it is ingested: a station's slowest write of one
#: file pauses well under this, and the night is hours long. ``RACKQC_SETTLE_S=0`` for tests.
DEFAULT_SETTLE_S = 5.0
#: What the ingester does with a symbolic link in the inbox: refuse it unread, or copy its bytes in.
SYMLINK_POLICIES = ("refuse", "copy")
_KEYS = ("data_dir", "db", "characteristics", "settle_s", "symlinks")


@dataclass(frozen=True)
class Settings:
    data_dir: Path
    db_url: str
    #: The plant's characteristic names -> contract keys (``[characteristics]`` of rackqc.toml).
    characteristics: dict[str, str] = field(default_factory=dict)
    #: Seconds a file must be unmodified before it is ingested (``settle_s``, ``RACKQC_SETTLE_S``).
    settle_s: float = DEFAULT_SETTLE_S
    #: ``refuse`` (default) or ``copy``: what a symbolic link in the inbox becomes (``symlinks``).
    symlinks: str = "refuse"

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
        settle = os.environ.get("RACKQC_SETTLE_S") or file.get("settle_s", DEFAULT_SETTLE_S)
        return cls(data_dir=resolved, db_url=db, characteristics=dict(file.get("characteristics", {})),
                   settle_s=_settle_s(settle, config_file), symlinks=_symlinks(file.get("symlinks", "refuse"),
                                                                              config_file))


def _settle_s(value, source: Path) -> float:
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        seconds = -1.0
    if not seconds >= 0:
        raise ValueError(f"{source} or RACKQC_SETTLE_S: settle_s {value!r} (expected seconds, a number >= 0)")
    return seconds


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
