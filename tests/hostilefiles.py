"""The hostile corpus of issue 16: edits of the plant's example files, made on demand.

Small files are committed in ``tests/data/hostile/``; the bench logs and CMM reports
(100-300 kB each) are one-line edits of ``tests/data/bench`` and ``tests/data/cmm``,
made here so that the repository does not carry a megabyte of near-copies. Each entry
says which example it starts from and what it changes (``tests/data/hostile/README.md``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from plantfiles import DATA

HOSTILE = DATA / "hostile"
_RACK = DATA / "bench" / "GS26-00002_rack_drive.csv"
_PINION = DATA / "bench" / "GS26-00001_pinion_drive.csv"


def _replace(old: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)
    return edit


def _metres_as_mm(text: str) -> str:
    """rack_position (4th column) divided by 1000, still labelled mm."""
    lines = text.splitlines(keepends=True)
    head = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    rows = []
    for line in lines[head + 1:]:
        cells = line.rstrip("\n").split(",")
        cells[3] = f"{float(cells[3]) / 1000:.7f}"
        rows.append(",".join(cells) + "\n")
    return "".join(lines[: head + 1] + rows)


def _last_characteristic_renamed(text: str) -> str:
    at = text.rindex("K2002/")
    end = text.index("\n", at)
    return text[:at] + text[at:end].split(" ")[0] + " Raumtemperatur" + text[end:]


#: name -> (example it is made from, the edit of its text).
EDITS: dict[str, tuple[Path, Callable[[str], str]]] = {
    "markup_header.csv": (_PINION, _replace("# test: pinion_drive", "# test: [/]")),
    "inch_stroke.csv": (_RACK, _replace("rack_position [mm]", "rack_position [in]")),
    "furlong_stroke.csv": (_RACK, _replace("rack_position [mm]", "rack_position [furlong]")),
    "metres_as_mm.csv": (_PINION, _metres_as_mm),
    "clock_9999.csv": (_PINION, _replace("# start_time: 2026-11-30T09:02:00", "# start_time: 9999-12-31T23:59:59")),
    "wrong_product.csv": (_PINION, _replace("# product: RP7-M20", "# product: RP9-M20")),
    "unknown_key.dfq": (DATA / "cmm" / "CMM1_20261130_b.dfq", _last_characteristic_renamed),
    "lf_duplicate.dfq": (DATA / "cmm" / "CMM1_20261130_a.dfq", lambda text: text.replace("\r\n", "\n")),
}


def hostile(name: str, folder: Path) -> Path:
    """The hostile file ``name`` in ``folder``: committed in tests/data/hostile, or made from its example."""
    if (HOSTILE / name).is_file():
        return HOSTILE / name
    source, edit = EDITS[name]
    target = Path(folder) / name
    target.parent.mkdir(parents=True, exist_ok=True)
    # Bytes as text without newline translation: CRLF stays CRLF unless the edit changes it.
    target.write_bytes(edit(source.read_bytes().decode("latin-1")).encode("latin-1"))
    return target
