"""``rackqc demo``'s night: the committed demo plant copied into a data folder and run end to end."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Callable

from rich.progress import Progress

from rackqc.pipeline.stages import run_nightly
from rackqc.sample_data import DEMO_PLANT
from rackqc.sample_data.plant import restore_report_times


def run_demo(data: Path, progress: Callable[[], Progress] | None = None,
             on_summary: Callable[[object], None] = lambda summary: None) -> int:
    """Copy the committed demo plant's inbox into ``data`` and run the nightly job on it; its exit code."""
    inbox = Path(data) / "demo-inbox"
    if inbox.exists():
        shutil.rmtree(inbox)
    shutil.copytree(DEMO_PLANT / "inbox", inbox)
    restore_report_times(inbox, json.loads((DEMO_PLANT / "truth.json").read_text(encoding="utf-8")))
    # The files were copied here, whole, a moment ago: nothing is still being written.
    return run_nightly(inbox, data, None, progress, on_summary=on_summary, settle_s=0)
