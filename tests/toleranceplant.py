"""Racks, products and a generated plant for the tolerance-design tests (tests/design)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.product import Product, parse_product
from rackqc.physics.analytical import stack_racks
from rackqc.physics.geometry import RackGeometry
from rackqc.sample_data.design import DEFAULT_PRODUCT_TOML
from rackqc.sample_data.racks import draw_batch, make_rack

#: The sample plant's drawing with yoke and roll limits near the middle of what its racks give,
#: so that racks both pass and fail (tests/qualityplant.py uses the same two limits).
TIGHT = {"yoke_clearance_max_um = 100.0": "yoke_clearance_max_um = 19.0",
         "roll_pp_max_deg = 0.12": "roll_pp_max_deg = 0.068"}


def tightened(text: str) -> str:
    for old, new in TIGHT.items():
        assert old in text
        text = text.replace(old, new)
    return text


@pytest.fixture(scope="session")
def product() -> Product:
    return parse_product(tightened(DEFAULT_PRODUCT_TOML), "tight limits")


def plant_racks(product: Product, n_batches: int, per_batch: int, seed: int) -> RackGeometry:
    """True racks of the sample plant's generator: ``n_batches`` heat-treatment batches."""
    rng = np.random.default_rng(seed)
    racks = []
    for b in range(n_batches):
        batch = draw_batch(f"B{b}", b, rng)
        racks += [make_rack(product, f"R{b}-{i}", batch, rng).geometry for i in range(per_batch)]
    return stack_racks(racks)


@pytest.fixture(scope="session")
def racks(product) -> RackGeometry:
    return plant_racks(product, 4, 150, seed=3)


#: Gear sets of the generated plant: enough that its stored yield is known to about ±6 points.
PLANT_SETS = 250
SEED_VAR = "RACKQC_TEST_SEED"


def fresh_seed() -> int:
    """A new seed every run (the check must hold on any plant), or $RACKQC_TEST_SEED to repeat one."""
    import os

    return int(os.environ.get(SEED_VAR) or int.from_bytes(os.urandom(3), "little"))


@dataclass
class PlantStore:
    data: Path
    db: str
    seed: int

    def plant(self, product_id: str = "RP7-M20"):
        from rackqc.config import Settings
        from rackqc.design.plant import load_plant
        from rackqc.read.database import Store

        store = Store(Settings.load(data_dir=self.data, db=self.db))
        try:
            with store.connect() as conn:
                return load_plant(conn, product_id)
        finally:
            store.engine.dispose()


@pytest.fixture(scope="session")
def generated_plant(tmp_path_factory) -> tuple[Path, int]:
    """A sample plant of a fresh seed, its drawing's yoke and roll limits tightened (the inbox is
    copied per database: ingest moves the files)."""
    from rackqc.sample_data.plant import generate_plant

    seed = fresh_seed()
    out = tmp_path_factory.mktemp(f"tolerance_plant_{seed}")
    generate_plant(out, PLANT_SETS, seed)
    drawing = next((out / "inbox" / "products").glob("*.toml"))
    drawing.write_text(tightened(drawing.read_text(encoding="utf-8")), encoding="utf-8")
    return out, seed


def _nightly(generated_plant, tmp_path_factory, url_of):
    import shutil

    from rackqc.pipeline.stages import run_nightly

    source, seed = generated_plant
    out = tmp_path_factory.mktemp("tolerance_store")
    shutil.copytree(source / "inbox", out / "inbox")
    url = url_of(out)
    run_nightly(out / "inbox", out / "data", url)
    return PlantStore(out / "data", url, seed)


@pytest.fixture(scope="session")
def plant_store(generated_plant, tmp_path_factory) -> PlantStore:
    """The generated plant after ``run_nightly`` (ingest, compute, quality) on SQLite."""
    return _nightly(generated_plant, tmp_path_factory, lambda out: f"sqlite:///{out / 'rackqc.sqlite'}")


@pytest.fixture(scope="session")
def plant_store_pg(generated_plant, tmp_path_factory) -> PlantStore:
    """The same plant after ``run_nightly`` on PostgreSQL."""
    from conftest import _fresh_pg_database

    urls = _fresh_pg_database()
    yield _nightly(generated_plant, tmp_path_factory, lambda out: next(urls))
    urls.close()
