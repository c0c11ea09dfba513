"""A small generated plant, written once per test session, for the dashboard tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from rackqc.sample_data.plant import generate_plant

from dashboard_store import HIDDEN, N_SETS, SEED, ingest_copy


@pytest.fixture(scope="session")
def plant_inbox(tmp_path_factory) -> Path:
    """The plant's inbox (never ingested itself: ingest a copy)."""
    out = tmp_path_factory.mktemp("plant")
    generate_plant(out, n_sets=N_SETS, seed=SEED, hidden=HIDDEN)
    return out / "inbox"


@pytest.fixture(scope="session")
def plant_store(plant_inbox, tmp_path_factory) -> Path:
    """The data folder of the plant after the nightly job (SQLite + Parquet)."""
    return ingest_copy(plant_inbox, tmp_path_factory.mktemp("store"), nightly=True)


# --- the dashboard in headless Chromium, one server and one browser for every browser test --------

@pytest.fixture(scope="session")
def app_url(plant_store, tmp_path_factory):
    from rackqc.config import Settings
    from rackqc.dashboard.app import create_app

    from headless import serve_in_thread

    app = create_app(Settings.load(data_dir=plant_store), cache_dir=tmp_path_factory.mktemp("dashboard-cache"))
    with serve_in_thread(app) as url:
        yield url


@pytest.fixture(scope="session")
def browser():
    from headless import chromium

    with chromium() as driver:
        yield driver


def _first(plant_store, sql: str):
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{plant_store / 'rackqc.sqlite'}")
    with engine.connect() as conn:
        value = conn.execute(text(sql)).scalar()
    engine.dispose()
    return value


@pytest.fixture(scope="session")
def serial(plant_store):
    return _first(plant_store, "SELECT min(gear_set_serial) FROM bench_runs WHERE test = 'rack_drive'")


@pytest.fixture(scope="session")
def failing_serial(plant_store):
    """A gear set the quality stage failed (the generated plant has one: its rack is ISO class 9 against 8)."""
    value = _first(plant_store, "SELECT min(gear_set_serial) FROM quality_flags WHERE source = 'measured' "
                                "AND status = 'fail'")
    assert value, "the generated plant has no failing gear set"
    return value
