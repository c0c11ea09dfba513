"""Model versions: one row per model configuration, found again by its name.

A version's configuration (model, effects, how their parameters were obtained)
is part of every prediction's input hash, so a new configuration is a new
version whose predictions are computed afresh, next to the old ones.
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass
from datetime import datetime
from functools import lru_cache
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

import rackqc
from rackqc.db import models

# The name becomes a folder of the series store (predictions/model=<name>/).
_NAME = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9_.+\-]*")


@dataclass(frozen=True)
class VersionSpec:
    name: str
    model: str
    effects: tuple[str, ...] = ()
    params_source: str = "none"          # baselines have no effect parameters

    def __post_init__(self):
        if not _NAME.fullmatch(self.name):
            raise ValueError(f"model version name {self.name!r}: letters, digits, '_', '-', '.', '+' only")

    def config(self) -> dict:
        return {"name": self.name, "model": self.model, "effects": list(self.effects),
                "params_source": self.params_source}


def baseline(model: str) -> VersionSpec:
    """The model alone, named after it."""
    return VersionSpec(name=model, model=model)


def ensure_versions(session: Session, specs: list[VersionSpec]) -> dict[str, models.ModelVersion]:
    """The row of every spec, created when new; a known name with another configuration is an error."""
    rows = {}
    for spec in specs:
        row = session.scalar(select(models.ModelVersion).where(models.ModelVersion.name == spec.name))
        if row is None:
            row = models.ModelVersion(name=spec.name, model=spec.model, effects=list(spec.effects),
                                      params_source=spec.params_source, code_version=code_version(),
                                      created_at=datetime.now())
            session.add(row)
            session.flush()
        elif spec_of(row) != spec:
            raise ValueError(f"model version {spec.name!r} exists with another configuration "
                             f"({spec_of(row).config()}); give the new one a new name")
        rows[spec.name] = row
    return rows


def spec_of(row: models.ModelVersion) -> VersionSpec:
    return VersionSpec(name=row.name, model=row.model, effects=tuple(row.effects), params_source=row.params_source)


@lru_cache(maxsize=1)
def code_version() -> str:
    """rackqc's version, and the git commit it runs from when it runs from a checkout."""
    try:
        described = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(rackqc.__file__).parent,
                                   capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return rackqc.__version__
    commit = described.stdout.strip()
    return f"{rackqc.__version__} ({commit})" if described.returncode == 0 and commit else rackqc.__version__
