"""The dashboard serving while a nightly run writes: no error, and every gear set it shows is whole.

``rackqc nightly`` runs in a subprocess while this process, as the dashboard
does, lists the gear sets (the Overview table's query), loads each one (the
gear-set page: its CMM report, bench runs, their Parquet samples and stored
predictions), loads the latest selection (the Statistics page) and fetches the
pages through the Flask test client. Every gear set seen must be complete;
files are committed one transaction each, CMM reports before bench files
(each reader's order, rackqc.pipeline.ingest.readers), and Parquet files are in place before the rows
that name them, so a reader can never see half a gear set.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from rackqc.config import Settings
from rackqc.dashboard.app import create_app
from rackqc.db.engine import make_engine, upgrade
from rackqc.read import queries
from rackqc.read.database import Store
from rackqc.read.gearset import ANALYTICAL, GearSetView, load_gear_set, load_selection
from rackqc.sample_data.plant import generate_plant

pytestmark = pytest.mark.slow

N_SETS = 6
PAGES = ("/", "/gear-set", "/statistics", "/models", "/diagnose", "/_dash-layout")


def assert_whole(view: GearSetView, runs_in_store) -> None:
    """A gear set as the dashboard shows it: a CMM report with its values, and every run's samples and prediction."""
    assert view.report["id"] is not None and len(view.cmm) > 0
    assert set(view.runs) == set(runs_in_store["test"])
    for test, run in view.runs.items():
        stored = runs_in_store[runs_in_store["id"] == run.run_id]
        assert len(stored) == 1 and len(run.data) == int(stored["n_samples"].iloc[0]) > 0
        yoke_or_torque = next(iter(run.predictions[ANALYTICAL].values()))
        assert len(yoke_or_torque) == len(run.data) and np.isfinite(yoke_or_torque).any()


def test_dashboard_shows_only_whole_gear_sets_while_the_nightly_writes(tmp_path, db_url):
    generate_plant(tmp_path / "plant", n_sets=N_SETS, seed=3)
    data = tmp_path / "data"
    engine = make_engine(db_url)
    upgrade(engine)          # the dashboard never migrates: the store exists before it starts
    engine.dispose()
    settings = Settings.load(data_dir=data, db=db_url)
    store = Store(settings)
    client = create_app(settings, cache_dir=tmp_path / "cache").server.test_client()

    nightly = subprocess.Popen([sys.executable, "-m", "rackqc.cli", "nightly", str(tmp_path / "plant" / "inbox"),
                                "--data", str(data), "--db", db_url, "--model", "analytical"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    seen_while_writing, loads, rounds = set(), 0, 0
    try:
        running = True
        while running:
            running = nightly.poll() is None      # one more round after it ends: the final store
            rounds += 1
            with store.connect() as conn:
                rows, total = queries.gear_set_page(conn, queries.Filters(), 0, 1000)
                assert len(rows) == total
            for serial in rows["serial"]:
                view = load_gear_set(store, serial)
                with store.connect() as conn:
                    assert_whole(view, queries.bench_runs(conn, [serial]))
                loads += 1
                if running:
                    seen_while_writing.add(serial)
            views, _ = load_selection(store, queries.Filters(), 50)
            assert {v.info["serial"] for v in views} <= set(rows["serial"]) | _serials(store)
            for page in PAGES:
                response = client.get(page)
                assert response.status_code == 200, (page, response.data[:500])
    finally:
        if nightly.poll() is None:
            # The whole group: its ingest workers, orphaned, would keep stderr open for good.
            os.killpg(nightly.pid, signal.SIGKILL)
        stderr = nightly.communicate(timeout=120)[1].decode()
        store.engine.dispose()
    assert nightly.returncode == 0, stderr[-2000:]
    assert total == N_SETS                                    # the last round saw the whole night
    print(f"dashboard rounds {rounds}, gear sets loaded {loads}, "
          f"{len(seen_while_writing)} of {N_SETS} seen while the nightly was writing")
    assert rounds >= 3 and seen_while_writing, "the nightly ended before the dashboard read anything during it"


def _serials(store: Store) -> set[str]:
    with store.connect() as conn:
        rows, _ = queries.gear_set_page(conn, queries.Filters(), 0, 1000)
    return set(rows["serial"])
