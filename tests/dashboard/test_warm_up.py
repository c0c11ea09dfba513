"""The dashboard computes what its pages open on before anyone asks (rackqc.dashboard.context.keep_warm).

Over a year of gear sets the totals, the trend, the error per model version and the capability
cost 2-5 s each; they are cached per store content, so without a warm-up the morning's first
visitor after the night pays them. A query that raises stands in for "not computed again": a
warmed aggregate is read from the cache and the raising query is never called.
"""

from __future__ import annotations

import time
from datetime import date

import pandas as pd

from rackqc.config import Settings
from rackqc.dashboard.app import create_app
from rackqc.dashboard.context import CACHE_KEY, STORE_KEY, keep_warm, shared_state, warm
from rackqc.pipeline.stages import run_compute, run_quality
from rackqc.read import queries

from dashboard_store import ingest_copy


def _never(conn):
    raise AssertionError("computed again: the warm-up did not cache it")


def _cached(app, key):
    return shared_state(app.server.config[STORE_KEY], app.server.config[CACHE_KEY], key, _never)


def test_every_page_s_opening_aggregates_are_cached_by_the_warm_up(plant_store, tmp_path):
    app = create_app(Settings.load(data_dir=plant_store), cache_dir=tmp_path / "cache")
    assert warm(app) == []                                   # every page's warm-up ran
    with app.server.config[STORE_KEY].connect() as conn:
        counts, errors = queries.counts(conn), queries.model_version_errors(conn)
        days = queries.test_days(conn)
    assert _cached(app, "counts") == counts
    pd.testing.assert_frame_equal(_cached(app, "model_version_errors"), errors)
    assert not _cached(app, ("trend", "day")).empty
    # The Overview's layout opens on the trend's figure and the table's first block, not a round trip.
    assert _cached(app, ("trend figure", "day"))["data"]
    first = _cached(app, ("grid", "first block", 100))
    assert first["endRow"] == 100 and first["response"]["rowData"] and first["response"]["rowCount"] > 0
    assert _cached(app, ("distinct", "station"))
    # What the date picker sends back: the ISO days of its range.
    filters = queries.Filters(day_from=date.fromisoformat(str(days[-1])[:10]), day_to=date.fromisoformat(str(days[0])[:10]))
    assert not _cached(app, ("capability", filters)).empty   # the key the Statistics page opens with


def test_the_warm_up_thread_follows_the_stages_writes(plant_inbox, tmp_path):
    data = ingest_copy(plant_inbox, tmp_path / "store")
    app = create_app(Settings.load(data_dir=data), cache_dir=tmp_path / "cache")
    keep_warm(app, every_s=0.2)
    deadline = time.monotonic() + 60

    def warmed_counts():
        while time.monotonic() < deadline:
            try:
                return _cached(app, "counts")
            except AssertionError:
                time.sleep(0.2)
        raise AssertionError("the warm-up thread never cached the totals")

    def stamp():
        with app.server.config[STORE_KEY].connect() as conn:
            return queries.store_stamp(conn)

    warmed_counts()
    first = stamp()
    run_compute(data, None)
    run_quality(data, None)
    assert stamp() != first                  # a stage wrote: the totals' key moved ...
    with app.server.config[STORE_KEY].connect() as conn:
        assert warmed_counts() == queries.counts(conn)   # ... and the thread cached them under the new one
