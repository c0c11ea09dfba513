"""Corrupted files through the whole nightly ingestion: quarantined whole with their error, or stored as read.

A smaller sample than the reader-level fuzzing (each example is a real ingest
into a store that already holds the product): what matters here is what the
ingestion does with the reader's answer. A rejected file leaves the store as it
was (no row, no Parquet file), lands in quarantine byte for byte with its
``.error.txt`` holding the reader's message; an accepted one is stored exactly
as the reader returned it.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pandas.testing import assert_frame_equal
from sqlalchemy import select

from rackqc.db import models
from rackqc.db.engine import make_engine, session_factory, upgrade
from rackqc.db.series import SeriesStore
from rackqc.pipeline.ingest.run import Destinations, ingest_inbox

from corruptfiles import FORMATS, Variant, outcome, variants, write_variant
from plantfiles import DATA, store_content

PRODUCT = DATA / "products" / "RP7-M20.toml"
EXAMPLES = 30


@pytest.fixture(scope="module")
def base_store(tmp_path_factory) -> Path:
    """A store holding the product only, copied for every example."""
    folder = tmp_path_factory.mktemp("base")
    inbox = folder / "inbox"
    inbox.mkdir()
    shutil.copy(PRODUCT, inbox / PRODUCT.name)
    summary, _ = _ingest(inbox, folder / "data")
    assert summary.counts["ingested"] == 1
    return folder / "data"


def _ingest(inbox: Path, data: Path):
    url = f"sqlite:///{data / 'rackqc.sqlite'}"
    data.mkdir(parents=True, exist_ok=True)
    engine = make_engine(url)
    upgrade(engine)
    try:
        summary = ingest_inbox(inbox, session_factory(engine), SeriesStore(data / "series"),
                               Destinations(data / "archive", data / "quarantine"), workers=1)
    finally:
        engine.dispose()
    return summary, url


def _parquet(data: Path) -> set[str]:
    return {str(p.relative_to(data)) for p in (data / "series").rglob("*.parquet")} if (data / "series").exists() else set()


def _without_log(content: dict) -> dict:
    return {k: v for k, v in content.items() if k != "log"}


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_corrupted_file_through_ingest_is_quarantined_whole_or_stored_as_read(data, base_store):
    kind = data.draw(st.sampled_from(list(FORMATS)))
    variant: Variant = data.draw(variants(kind))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        store = tmp / "data"
        shutil.copytree(base_store, store)
        before, parquet_before = store_content(f"sqlite:///{store / 'rackqc.sqlite'}"), _parquet(store)
        path = write_variant(tmp / "inbox" / kind, variant)
        record, error = outcome(kind, path)        # the reader's own answer, checked for clarity

        summary, url = _ingest(tmp / "inbox", store)
        after = store_content(url)

        if summary.counts["quarantined"]:
            (_, message), = summary.errors
            if error is not None:                  # the reader's error, word for word
                assert message == str(error)
            else:                                  # readable, but contradicts the store (e.g. an unknown product)
                assert message.startswith(str(path)) and "the reader failed" not in message, message
            quarantined = store / "quarantine" / kind / path.name
            assert quarantined.read_bytes() == variant.damaged
            assert quarantined.with_name(path.name + ".error.txt").read_text(encoding="utf-8") == message + "\n"
            assert _without_log(after) == _without_log(before) and _parquet(store) == parquet_before
            assert (path.name, _sha(quarantined), "quarantined") in after["log"]
        elif summary.counts["skipped"]:            # damage that changed no byte (ASCII "re-encoded" as cp1252)
            assert variant.damaged == PRODUCT.read_bytes() and after == before
        else:
            assert record is not None and summary.counts["ingested"] == 1, summary
            _assert_stored_as_read(kind, record, url, store)
        assert not path.exists()                   # filed either way, never left half-done or deleted


def _sha(path: Path) -> str:
    from rackqc.pipeline.ingest.inbox import sha256_of

    return sha256_of(path)


def _assert_stored_as_read(kind: str, record, url: str, store: Path) -> None:
    engine = make_engine(url)
    with session_factory(engine)() as s:
        if kind in ("dfq", "calypso"):
            rows = s.execute(select(models.CmmValue.key, models.CmmValue.value)).all()
            assert len(rows) == len(record.values)
            stored = sorted((k, v) for k, v in rows if v is not None)
            read = sorted((k, v) for k, v in zip(record.values["key"], record.values["value"]) if v == v)
            assert stored == read
        elif kind in ("bench_csv", "bench_tdms"):
            run, = s.scalars(select(models.BenchRun))
            samples = SeriesStore(store / "series").read_run(run.series_path)
            assert_frame_equal(samples[list(record.data.columns)], record.data, check_dtype=False, check_exact=True)
        else:
            assert s.get(models.Product, record.id).design == record.model_dump(mode="json")
    engine.dispose()
