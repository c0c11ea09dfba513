"""What is in the inbox: each plant file, which reader it needs, and its companions."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

#: Reader kind by file name ending; checked in order, first match wins.
KINDS = (
    ("_chr.txt", "calypso"),
    (".dfq", "dfq"),
    (".tdms", "bench_tdms"),
    (".csv", "bench_csv"),
    (".toml", "product"),
)

#: Files that only travel with another one: (own ending, ending of the file they belong to).
COMPANIONS = (("_hdr.txt", "_chr.txt"), (".tdms_index", ".tdms"))

#: Products first: CMM reports and bench runs are checked against known products.
ORDER = {"product": 0, "dfq": 1, "calypso": 1, "bench_tdms": 2, "bench_csv": 2, None: 3}


@dataclass
class InboxItem:
    """One file to ingest; ``companions`` are archived or quarantined with it."""

    path: Path
    kind: str | None                   # None: no reader knows this file
    companions: list[Path] = field(default_factory=list)


def kind_of(path: Path) -> str | None:
    name = path.name.lower()
    return next((kind for ending, kind in KINDS if name.endswith(ending)), None)


def companion_owner(path: Path) -> Path | None:
    """The file a companion belongs to (existing or not), or None if ``path`` is no companion."""
    name = path.name
    for own, owner in COMPANIONS:
        if name.lower().endswith(own):
            return path.with_name(name[: len(name) - len(own)] + owner)
    return None


def scan(inbox: Path) -> tuple[list[InboxItem], list[Path]]:
    """Items to ingest, in processing order, and companions still waiting for their file.

    A waiting companion (a ``_hdr.txt`` whose ``_chr.txt`` has not arrived) stays
    in the inbox: it is not an error, and it must not be lost.
    """
    files = sorted(p for p in inbox.rglob("*") if p.is_file() and not p.name.startswith("."))
    items: dict[Path, InboxItem] = {}
    waiting: list[Path] = []
    for path in files:
        if companion_owner(path) is None:
            items[path] = InboxItem(path, kind_of(path))
    for path in files:
        owner = companion_owner(path)
        if owner is None:
            continue
        if owner in items:
            items[owner].companions.append(path)
        else:
            waiting.append(path)
    ordered = sorted(items.values(), key=lambda item: (ORDER[item.kind], str(item.path)))
    return ordered, waiting


def sha256_of(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()
