"""Every plant file format rackqc reads: the built-in readers and those of installed packages.

A reader keeps the :class:`Reader` protocol: the file-name endings it claims, its
kind (the name in the ingest log), its processing order (products before the CMM
reports and bench runs that are checked against them), the endings of companion
files that travel with its files (a CALYPSO ``_hdr.txt``, a TDMS ``.tdms_index``)
and ``read(path, keymap)``, which returns one of the records of
:mod:`rackqc.domain.records` (:class:`CmmReport`, :class:`BenchRun`) or a
:class:`~rackqc.domain.product.Product`. The ingest stage stores a record by its
type, so a reader of a new format is one file, registered through the
``rackqc.readers`` entry-point group of its package (docs/ingest.md)::

    [project.entry-points."rackqc.readers"]
    keyence = "plant_formats.keyence:READER"

Like effects (:mod:`rackqc.effects.registry`), the built-ins come first and win
their kinds and endings; an entry point that fails to load or breaks the protocol
is left out with a ``RuntimeWarning`` naming it, and never takes the others down.
"""

from __future__ import annotations

import functools
import importlib.metadata
import inspect
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

ENTRY_POINT_GROUP = "rackqc.readers"

#: Processing order: products first, then CMM reports, then bench runs (checked against both).
PRODUCT_ORDER, CMM_ORDER, BENCH_ORDER = 0, 1, 2


@runtime_checkable
class Reader(Protocol):
    """What the ingest stage needs of a file format's reader."""

    kind: str                          # an identifier, the ingest log's ``kind``
    endings: tuple[str, ...]           # lower-case file-name endings it claims, e.g. (".dfq",)
    order: int                         # files of a lower order are ingested first in a run
    companions: tuple[str, ...]        # endings of files that belong to one of its files, e.g. ("_hdr.txt",)

    def read(self, path: Path, keymap=None):
        """The file's record in canonical units; raises ReadError for a file that breaks the contract."""


@dataclass(frozen=True)
class FileReader:
    """A :class:`Reader` made of a read function; ``takes_keymap`` for CMM readers that map characteristic names."""

    kind: str
    endings: tuple[str, ...]
    order: int
    function: Callable
    companions: tuple[str, ...] = ()
    takes_keymap: bool = False

    def read(self, path: Path, keymap=None):
        return self.function(path, keymap=keymap) if self.takes_keymap else self.function(path)


def _builtin_readers() -> list[Reader]:
    # Imported here, not at the top: a worker or a test asking only for endings pays no reader imports.
    from rackqc.domain.product import read_product
    from rackqc.pipeline.ingest.bench_csv import read_bench_csv
    from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms
    from rackqc.pipeline.ingest.calypso import read_calypso
    from rackqc.pipeline.ingest.dfq import read_dfq

    return [
        FileReader("calypso", ("_chr.txt",), CMM_ORDER, read_calypso, ("_hdr.txt",), takes_keymap=True),
        FileReader("dfq", (".dfq",), CMM_ORDER, read_dfq, takes_keymap=True),
        FileReader("bench_tdms", (".tdms",), BENCH_ORDER, read_bench_tdms, (".tdms_index",)),
        FileReader("bench_csv", (".csv",), BENCH_ORDER, read_bench_csv),
        FileReader("product", (".toml",), PRODUCT_ORDER, read_product),
    ]


@dataclass(frozen=True)
class Registry:
    """The readers in claim order (built-ins first); the first whose ending a name has reads it."""

    readers: tuple[Reader, ...]
    sources: dict[str, str] = field(default_factory=dict)      # kind -> "builtin" or "entry point <spec>"

    def by_kind(self, kind: str) -> Reader:
        return next(r for r in self.readers if r.kind == kind)

    def for_name(self, name: str) -> Reader | None:
        """The reader of a file called ``name``, or None if no reader claims it."""
        lower = name.lower()
        return next((r for r in self.readers if any(lower.endswith(e) for e in r.endings)), None)

    def owner_ending(self, name: str) -> tuple[str, str] | None:
        """``(companion ending, its reader's ending)`` if ``name`` is a companion file, else None."""
        lower = name.lower()
        for reader in self.readers:
            for own in reader.companions:
                if lower.endswith(own):
                    return own, reader.endings[0]
        return None

    def expected(self) -> str:
        """The claimed endings, for the message of a file no reader knows."""
        return ", ".join(f"*{e}" for r in self.readers for e in r.endings)


def registry() -> Registry:
    """The built-in readers and those of the ``rackqc.readers`` entry points (loaded once per process)."""
    return _load()


def clear_cache() -> None:
    """Forget the loaded entry points (the next :func:`registry` loads them again), e.g. after an install."""
    _load.cache_clear()


def contract_problems(reader: object) -> list[str]:
    """What is wrong with ``reader`` as a :class:`Reader` (empty list: it keeps the protocol)."""
    problems = []
    kind = getattr(reader, "kind", None)
    if not isinstance(kind, str) or not kind.isidentifier():
        problems.append(f"has no kind (attribute 'kind' must be an identifier, found {kind!r})")
    for name in ("endings", "companions"):
        value = getattr(reader, name, None)
        if not isinstance(value, tuple) or not all(isinstance(e, str) and e and e == e.lower() for e in value):
            problems.append(f"attribute '{name}' must be a tuple of non-empty lower-case endings, found {value!r}")
    if not getattr(reader, "endings", ()):
        problems.append("claims no file-name ending")
    order = getattr(reader, "order", None)
    if not isinstance(order, int) or isinstance(order, bool):
        problems.append(f"attribute 'order' must be an int, found {order!r}")
    if not callable(getattr(reader, "read", None)):
        problems.append("has no read(path, keymap) method")
    return problems


@functools.lru_cache(maxsize=1)
def _load() -> Registry:
    readers = _builtin_readers()
    sources = {r.kind: "builtin" for r in readers}
    for spec, reader in _entry_point_readers():
        problems = contract_problems(reader)
        taken = [e for e in getattr(reader, "endings", ()) if any(e.endswith(o) for r in readers for o in r.endings)]
        if not problems and reader.kind in sources:
            problems = [f"kind '{reader.kind}' is already defined by {sources[reader.kind]}; keeping that one"]
        elif not problems and taken:
            problems = [f"endings {taken} are already claimed by another reader; keeping that one"]
        if problems:
            _warn(spec, "; ".join(problems))
            continue
        readers.append(reader)
        sources[reader.kind] = f"entry point {spec}"
    return Registry(tuple(readers), sources)


def _entry_point_readers() -> list[tuple[str, object]]:
    out = []
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        spec = f"{ep.name} = {ep.value}"
        try:
            obj = ep.load()
            out.append((spec, obj() if inspect.isclass(obj) else obj))   # a class is taken as its instance
        except Exception as exc:  # noqa: BLE001 - a broken package must not take the registry down
            _warn(spec, f"failed to load: {type(exc).__name__}: {exc}")
    return out


def _warn(spec: str, reason: str) -> None:
    warnings.warn(f"rackqc reader entry point {spec}: {reason}", RuntimeWarning, stacklevel=3)
