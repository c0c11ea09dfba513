"""The Parquet time-series store: one file per bench run, partitioned by gear set.

Layout ``<root>/gear_set=<serial>/<run_key>.parquet`` (hive style), so one gear
set's runs are read from its own folder without touching any other. Channels are
float64 in the canonical units of ``records.CHANNEL_UNITS``, with their units in
the schema metadata so a file explains itself; ``stroke`` and ``direction`` are int8.
"""

from __future__ import annotations

import ctypes
import functools
import json
import os
import re
import stat
import sys
import tempfile
import time
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rackqc.domain.channels import CHANNEL_UNITS

UNITS_KEY = b"rackqc.units"
#: Folder of the compute stage's prediction files under the series root, one series store per model version.
PREDICTIONS_DIR = "predictions"
# Dictionary encoding never pays on measured floats (every value differs) and costs half
# the write time; runs are found by their folder, so column statistics buy nothing either.
# LZ4 (the format's LZ4_RAW codec) with the floats' bytes split by significance
# (BYTE_STREAM_SPLIT, per float column in _encode) measured smaller than snappy (106 against
# 136 kB a run), cheaper to write (0.76 against 0.83 ms) and to read (0.67 against 0.94 ms;
# benchmarks/bench_ingest.py --codecs, docs/performance.md "The bench-log readers' CPU");
# stores written with snappy read as before: the codec and the encoding are per column chunk.
WRITE_OPTIONS = {"use_dictionary": False, "write_statistics": False, "compression": "lz4_raw"}
INDEX_COLUMNS = ("stroke", "direction")
REQUIRED_COLUMNS = ("time", *INDEX_COLUMNS)
RUN_KEY_COLUMN = "run_key"

# Serials and run keys become folder and file names: no separators, no leading dot
# (pyarrow and our own listing skip dot files, which is how temp files stay invisible).
_SAFE_NAME = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9_.\-]*")
# A run file as write_run names it, relative to the store: gear_set=<serial>/<run key>.parquet.
_RUN_PATH = re.compile(rf"gear_set={_SAFE_NAME.pattern}/{_SAFE_NAME.pattern}\.parquet")
# A write's temp file: ".<run key>.<mkstemp's random letters>.tmp", beside its target.
_TEMP_SUFFIX = ".tmp"
_TEMP_NAME = re.compile(rf"\.{_SAFE_NAME.pattern}\.[a-z0-9_]+{re.escape(_TEMP_SUFFIX)}")
#: Age (s, by mtime) from which a temp file is a killed writer's: a live write takes well under a
#: second, and an hour is wide of a stalled one and of clock skew on a shared file system.
STALE_AFTER_S = 3600.0


def run_key(test: str, sha256: str) -> str:
    """The file name of a bench run: its test and the first 12 hex digits of its source file's sha256."""
    return f"{test}_{sha256[:12]}"


class SeriesStore:
    def __init__(self, root: str | Path):
        self.root = Path(root)

    def write_run(self, gear_set_serial: str, run_key: str, data: pd.DataFrame | pa.Table | Mapping,
                  durable: bool = True) -> str:
        """Store one run atomically, replacing any earlier file of the same run; returns its relative path.

        ``durable=False`` leaves a new file in the page cache (a crash of the process loses nothing,
        a power cut may): the caller makes many runs durable at once with :meth:`sync`. A file it
        replaces may be one a committed row points at, so the new content reaches the disk before
        the rename all the same: a power cut leaves the old file or the new one, never an empty one.
        """
        relative = f"gear_set={_safe(gear_set_serial)}/{_safe(run_key)}.parquet"
        # Encoded whole before any file exists: a run that cannot be encoded leaves nothing behind.
        payload = _encode(to_table(data))
        final = os.path.join(self.root, relative)
        folder = os.path.dirname(final)
        os.makedirs(folder, exist_ok=True)

        # Same folder as the target, so os.replace is a rename on one file system: readers see
        # the old file or the whole new one, and a crash leaves at most a hidden temp file.
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{run_key}.", suffix=_TEMP_SUFFIX)
        try:
            try:
                # mkstemp makes the file private (0600); the dashboard may run as another user.
                os.fchmod(fd, 0o644)
                _write_all(fd, payload)
                if durable or os.path.exists(final):
                    os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, final)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        if durable:
            _fsync_dir(Path(folder))
        return relative

    def sync(self) -> None:
        """Every run written so far on disk, renames included: one file-system sync, not two fsyncs per run."""
        self.root.mkdir(parents=True, exist_ok=True)
        _syncfs(self.root)

    def remove_stale_temporaries(self, older_than_s: float = STALE_AFTER_S) -> list[Path]:
        """Remove the temp files that killed writers left in this store's gear-set folders; returns them.

        Only this store's own temp names, and only those untouched for ``older_than_s``: a live
        writer's temp is seconds old. Age, not the writer's pid: ingesters on other machines or in
        other containers share the folder, and their pids mean nothing here.
        """
        removed = []
        now = time.time()
        for path in self.root.glob(f"gear_set=*/.*{_TEMP_SUFFIX}"):
            try:
                info = path.lstat()
                if (_TEMP_NAME.fullmatch(path.name) and stat.S_ISREG(info.st_mode)
                        and now - info.st_mtime > older_than_s):
                    path.unlink()
                    removed.append(path)
            except FileNotFoundError:
                pass            # renamed into place, or removed by another cleanup, since the listing
        return removed

    def exists(self, relative_path: str) -> bool:
        """Whether the run file is there. A path in the store's own layout (what :meth:`write_run`
        returns: safe names, no ``..``) cannot leave the store, so it is only looked up; the database
        writer asks this of every bench file, and resolving the path cost it a stat per folder level."""
        if _RUN_PATH.fullmatch(relative_path):
            return os.path.exists(os.path.join(self.root, relative_path))
        return self._resolve(relative_path).exists()

    def read_run(self, relative_path: str) -> pd.DataFrame:
        """One run's samples; ``frame.attrs["units"]`` maps each channel to its unit."""
        return _to_frame(_read_file(self._resolve(relative_path)))

    def read_arrays(self, relative_path: str, columns: Sequence[str]) -> dict[str, np.ndarray]:
        """Those of ``columns`` the run has, as numpy arrays, nothing else read: a check needs 3 of
        a run's 8 columns, and no data frame (pandas' conversion costs more than the read)."""
        file = pq.ParquetFile(self._resolve(relative_path))
        table = file.read(columns=[c for c in columns if c in file.schema_arrow.names])
        return {name: table.column(name).to_numpy() for name in table.column_names}

    def units(self, relative_path: str) -> dict[str, str]:
        """Channel -> unit of a stored run, from the file footer only."""
        return _units(pq.read_schema(self._resolve(relative_path)))

    def read_gear_set(self, serial: str) -> pd.DataFrame:
        """All runs of one gear set, with a categorical ``run_key`` column; only its own folder is read."""
        folder = self.root / f"gear_set={_safe(serial)}"
        tables = [_with_run_key(_read_file(p), p.stem) for p in sorted(folder.glob("[!.]*.parquet"))]
        if not tables:
            tables = [_with_run_key(to_table(pd.DataFrame({c: [] for c in REQUIRED_COLUMNS})), "")]
        # Runs of different tests record different channels: a channel a run lacks is NaN there.
        merged = pa.concat_tables(tables, promote_options="default")
        units = {name: unit for t in tables for name, unit in _units(t.schema).items()}
        order = [RUN_KEY_COLUMN, *(c for c in CHANNEL_UNITS if c in units), *INDEX_COLUMNS]
        return _to_frame(merged.select(order).replace_schema_metadata({UNITS_KEY: json.dumps(units).encode()}))

    def remove(self, relative_path: str) -> None:
        """Remove a run whose SQL rows never committed (the plant file itself is kept elsewhere)."""
        self._resolve(relative_path).unlink(missing_ok=True)

    def _resolve(self, relative_path: str) -> Path:
        path = (self.root / relative_path).resolve()
        if not path.is_relative_to(self.root.resolve()):
            raise ValueError(f"{relative_path!r} is outside the series store {self.root}")
        return path


def to_table(data: pd.DataFrame | pa.Table | Mapping) -> pa.Table:
    """The stored form of a run: canonical channels as float64, then stroke and direction as int8.

    ``data`` may also map column -> numpy array (``BenchRun.columns``): float64 arrays become
    Arrow columns without a copy, which is what ingestion passes.
    """
    columns = list(data.column_names if isinstance(data, pa.Table) else data.keys())
    unknown = [c for c in columns if c not in CHANNEL_UNITS and c not in INDEX_COLUMNS]
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if unknown or missing:
        raise ValueError(
            f"bench series columns: unknown {unknown}, missing {missing} "
            f"(expected channels of records.CHANNEL_UNITS plus {list(INDEX_COLUMNS)})"
        )

    def column(name: str) -> pa.Array | pa.ChunkedArray:
        if isinstance(data, pa.Table):
            return data.column(name)
        # from_pandas=False keeps NaN a NaN (a value), where pandas semantics would make it a null.
        # (A Series or a numpy array alike.)
        return pa.array(data[name], from_pandas=False)

    channels = [c for c in CHANNEL_UNITS if c in columns]
    fields = [pa.field(c, pa.float64(), nullable=True) for c in channels]
    fields += [pa.field(c, pa.int8(), nullable=False) for c in INDEX_COLUMNS]
    units = {c: CHANNEL_UNITS[c] for c in channels}
    schema = pa.schema(fields, metadata={UNITS_KEY: json.dumps(units).encode()})

    arrays = []
    for f in schema:
        array = column(f.name)
        if not f.nullable and array.null_count:
            raise ValueError(f"bench series column {f.name!r} has {array.null_count} missing values")
        if array.type == f.type:          # float64 samples from the readers: nothing to cast, nothing to check
            arrays.append(array)
            continue
        try:
            # safe=True: a stroke of 300 or a direction of 0.5 is an error, not a wrapped or truncated number.
            arrays.append(array.cast(f.type, safe=True))
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
            raise ValueError(f"bench series column {f.name!r} is not {f.type}: {exc}") from exc
    return pa.Table.from_arrays(arrays, schema=schema)


def _encode(table: pa.Table) -> pa.Buffer:
    """The Parquet bytes of a run, in memory.

    Encoding into an Arrow buffer and writing it with one system call cost 0.4 ms a run less
    than letting pyarrow write its pages one by one through a Python file object.
    """
    floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, use_byte_stream_split=floats or False, **WRITE_OPTIONS)
    return sink.getvalue()


def _write_all(fd: int, payload) -> None:
    """All of ``payload`` to ``fd``: a write may take fewer bytes than it was given."""
    view = memoryview(payload)
    while view:
        view = view[os.write(fd, view):]


def _read_file(path: Path) -> pa.Table:
    # One file, not a dataset: pq.read_table's dataset discovery cost a quarter of a run's read.
    with pq.ParquetFile(path) as file:
        return file.read()


def _with_run_key(table: pa.Table, key: str) -> pa.Table:
    keys = pa.DictionaryArray.from_arrays(pa.array(np.zeros(len(table), dtype=np.int32)), pa.array([key]))
    return table.add_column(0, RUN_KEY_COLUMN, keys)


def _to_frame(table: pa.Table) -> pd.DataFrame:
    frame = table.to_pandas()
    frame.attrs["units"] = _units(table.schema)
    return frame


def _units(schema: pa.Schema) -> dict[str, str]:
    return json.loads((schema.metadata or {}).get(UNITS_KEY, b"{}"))


def _safe(name: str) -> str:
    if not _SAFE_NAME.fullmatch(name):
        raise ValueError(f"{name!r} cannot name a series file (letters, digits, '_', '-', '.'; no leading '.')")
    return name


def _fsync_dir(folder: Path) -> None:
    # Makes the rename itself durable; without it a power cut may bring back the old file.
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _syncfs(folder: Path) -> None:
    # syncfs(2) flushes the one file system the store is on (Linux); elsewhere sync(2) flushes all.
    if not sys.platform.startswith("linux"):
        os.sync()
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        if _libc().syncfs(fd) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"syncfs of the series store failed: {os.strerror(err)}", str(folder))
    finally:
        os.close(fd)


@functools.cache
def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)
