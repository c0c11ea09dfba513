"""Shared by the compute and export tests: a small generated plant, its store, and its raw files.

The raw files are read with the readers directly, so the tests can recompute a
prediction without the store and compare it with what compute stored.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sqlalchemy import delete, select

from rackqc.db import models
from rackqc.db.engine import make_engine, session_factory
from rackqc.db.series import SeriesStore
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product, read_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms
from rackqc.pipeline.ingest.calypso import read_calypso
from rackqc.pipeline.ingest.dfq import read_dfq
from rackqc.pipeline.stages import run_compute, run_ingest
from rackqc.sample_data.plant import generate_plant
from rackqc.sample_data.racks import characteristics
from rackqc.sample_data.writers import RackMeasurement, write_dfq

N_SETS, SEED = 6, 1
PRODUCT_FILE = "products/RP7-M20.toml"


@pytest.fixture(scope="session")
def generated_plant(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compute_plant")
    generate_plant(out, N_SETS, SEED)
    return out


@pytest.fixture(scope="session")
def truth(generated_plant) -> dict:
    return json.loads((generated_plant / "truth.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def product(generated_plant) -> Product:
    return read_product(generated_plant / "inbox" / PRODUCT_FILE)


@pytest.fixture
def inbox(generated_plant, tmp_path) -> Path:
    """A fresh copy of the plant's inbox, for the test to change before ingestion."""
    return Path(shutil.copytree(generated_plant / "inbox", tmp_path / "inbox"))


@dataclass
class Store:
    data: Path
    db: str

    @property
    def series(self) -> SeriesStore:
        return SeriesStore(self.data / "series")

    def ingest(self, folder: Path) -> None:
        assert run_ingest(folder, self.data, self.db).exit_code == 0

    def compute(self, model: str = "analytical", **kwargs):
        return run_compute(self.data, self.db, model, **kwargs)

    def rows(self) -> dict[tuple[str, str], dict]:
        """(model version, run file stem) -> the prediction row's columns."""
        engine = make_engine(self.db)
        try:
            with session_factory(engine)() as s:
                found = s.execute(select(models.Prediction, models.ModelVersion.name, models.BenchRun.series_path)
                                  .join(models.ModelVersion).join(models.BenchRun)).all()
        finally:
            engine.dispose()
        return {(name, Path(path).stem): {c.name: getattr(p, c.name) for c in models.Prediction.__table__.columns}
                for p, name, path in found}

    def predictions(self) -> tuple[dict, dict]:
        """What compute stored, whoever computed it: the rows without id and time, and their frames."""
        rows = {key: {c: v for c, v in row.items() if c not in ("id", "computed_at")}
                for key, row in self.rows().items()}
        return rows, {key: self.series.read_run(row["series_path"]) for key, row in rows.items()
                      if row["series_path"]}

    def forget_predictions(self) -> None:
        """No prediction rows or files, as before the first compute."""
        engine = make_engine(self.db)
        with session_factory(engine).begin() as s:
            s.execute(delete(models.Prediction))
        engine.dispose()
        shutil.rmtree(self.series.root / "predictions", ignore_errors=True)

    def scalars(self, query) -> list:
        engine = make_engine(self.db)
        try:
            with session_factory(engine)() as s:
                return list(s.scalars(query))
        finally:
            engine.dispose()


@pytest.fixture
def store(tmp_path, db_url) -> Store:
    """An empty store; ``store.ingest(inbox)`` fills it."""
    return Store(tmp_path / "rackqc-data", db_url)


def read_cmm(path: Path) -> pd.DataFrame:
    return (read_calypso(path) if path.name.endswith("_chr.txt") else read_dfq(path)).values


def read_bench(path: Path):
    return read_bench_tdms(path) if path.suffix == ".tdms" else read_bench_csv(path)


def rack_rows(cmm_path: Path, rack_serial: str, measured_at: datetime | None = None) -> pd.DataFrame:
    """One rack's rows of a raw CMM file (of one measurement, when the file holds several)."""
    values = read_cmm(cmm_path)
    rows = values[values["rack_serial"] == rack_serial]
    if measured_at is not None:
        rows = rows[rows["measured_at"] == pd.Timestamp(measured_at)]
    assert len(rows), f"{cmm_path} has no values of rack {rack_serial}"
    return rows


def run_truth(truth: dict, serial: str, test: str) -> dict:
    return next(r for r in truth["gear_sets"][serial]["runs"] if r["test"] == test)


def used_report(truth: dict, serial: str, test: str) -> dict:
    """The report truth.json says the run's prediction should use."""
    run = run_truth(truth, serial, test)
    rack = truth["gear_sets"][serial]["rack_serial"]
    return max((r for r in truth["racks"][rack]["reports"] if r["file"] == run["cmm_file"]
                and r["measured_at"] < run["start_time"]), key=lambda r: r["measured_at"])


def expected_prediction(inbox: Path, cmm_rows: pd.DataFrame, bench_file: str):
    """The analytical model on raw files, without the store: (measured frame, Prediction)."""
    product = read_product(inbox / PRODUCT_FILE)
    rack = RackGeometry.from_cmm(cmm_rows, product)
    data = read_bench(inbox / bench_file).data
    kin = Kinematics(time_s=data["time"].to_numpy(), rack_position_mm=data["rack_position"].to_numpy(),
                     direction=data["direction"].to_numpy(), pinion_angle_deg=data["pinion_angle"].to_numpy())
    return data, AnalyticalModel(product).predict(rack, kin)


def write_report(path: Path, product: Product, rack_serial: str, measured_at: datetime, values: dict[str, float],
                 drop: tuple[str, ...] = ()) -> Path:
    """A one-rack DFQ report with ``values`` (contract key -> canonical value), without the keys in ``drop``."""
    chars = [c for c in characteristics(product) if c.key not in drop]
    measurement = RackMeasurement(rack_serial, measured_at, [float(values[c.key]) for c in chars])
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_dfq(path, product.id, f"Steering rack {product.id}", chars, [measurement], form="kfield")


def report_time(truth: dict, serial: str) -> datetime:
    """When the report the gear set's rack drive uses was measured."""
    return datetime.fromisoformat(used_report(truth, serial, "rack_drive")["measured_at"])


def remeasurement(plant: Path, truth: dict, product: Product, serial: str, path: Path, at: datetime,
                  change: dict[str, float] | None = None, drop: tuple[str, ...] = ()) -> Path:
    """A one-rack DFQ report at ``path``: the gear set's rack as its rack-drive report has it, measured
    at ``at``, with ``change`` added to its values and without the keys in ``drop``."""
    rack = truth["gear_sets"][serial]["rack_serial"]
    values = report_values(plant / "inbox" / used_report(truth, serial, "rack_drive")["file"], rack)
    for key, delta in (change or {}).items():
        values[key] += delta
    return write_report(path, product, rack, at, values, drop)


def report_values(cmm_path: Path, rack_serial: str) -> dict[str, float]:
    rows = rack_rows(cmm_path, rack_serial)
    return dict(zip(rows["key"], rows["value"].astype(float)))


def rms_after_offset(measured, predicted) -> float:
    residual = np.asarray(measured, float) - np.asarray(predicted, float)
    return float(np.sqrt(np.mean((residual - residual.mean()) ** 2)))
