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
