"""The command line as a user runs it: a subprocess of ``python -m rackqc.cli`` (the console
entry point's code), on the committed demo plant's store."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest


@dataclass(frozen=True)
class Ran:
    code: int
    out: str
    err: str

    @property
    def messages(self) -> list[str]:
        """stderr's lines without progress bars: what the user reads."""
        return [line for line in self.err.splitlines() if line.strip() and "━" not in line]


def rackqc(*args: str, cwd: Path | None = None, env: dict | None = None, timeout: float = 300) -> Ran:
    """``rackqc ARGS`` in a fresh process, 100 columns wide, no store configured but what ARGS say."""
    # RACKQC_SETTLE_S stays (tests/conftest.py: the suite's files are whole when they are ingested).
    environ = {k: v for k, v in os.environ.items() if not k.startswith("RACKQC_") or k == "RACKQC_SETTLE_S"}
    environ.update({"COLUMNS": "100", **(env or {})})
    done = subprocess.run([sys.executable, "-m", "rackqc.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=environ, timeout=timeout)
    return Ran(done.returncode, done.stdout, done.stderr)


@pytest.fixture(scope="session")
def demo_store(tmp_path_factory) -> Path:
    """The data folder of ``rackqc demo``'s night (the committed demo plant, 30 gear sets)."""
    from rackqc.cli.demo import run_demo

    data = tmp_path_factory.mktemp("demo") / "data"
    assert run_demo(data) == 0
    return data
