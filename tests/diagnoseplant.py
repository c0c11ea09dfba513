"""A small generated plant with a hidden pinion runout through ``run_nightly`` (analytical model
only, to stay fast), once per database, for the stored-diagnosis tests."""

from __future__ import annotations

import pytest

from rackqc.pipeline.stages import run_nightly
from rackqc.sample_data.plant import generate_plant

from qualityplant import QualityStore, _one

N_SETS, SEED = 6, 15
PINION_LOT_SIZE = (2, 3)
#: Hidden in every bench run of the plant, so that the diagnoses have an effect to conclude.
HIDDEN = ("pinion_runout",)


@pytest.fixture(scope="session", params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def diagnosis_store(request, tmp_path_factory):
    """The plant after ``run_nightly(..., model="analytical")``; tests may rerun stages but must
    leave it as they found it."""
    from conftest import _fresh_pg_database  # tests/conftest.py: a database of its own, dropped after

    out = tmp_path_factory.mktemp(f"diagnosis_plant_{request.param}")
    # Lots of 2-3 pinions: several pinion lots among the few gear sets, for the pinion-lot queries.
    truth = generate_plant(out, N_SETS, SEED, hidden=HIDDEN, pinion_lot_size=PINION_LOT_SIZE)
    urls = _fresh_pg_database() if request.param == "postgres" else _one(f"sqlite:///{out / 'rackqc.sqlite'}")
    url = next(urls)
    assert run_nightly(out / "inbox", out / "data", url, model="analytical") == 0
    yield QualityStore(out / "data", url, truth)
    urls.close()
