"""Plants for the diagnosis proof: fresh seeds, real files, real readers.

Every session draws a fresh seed (``secrets.randbits(32)``) unless
``RACKQC_TEST_SEED`` fixes it; the seed is printed in the report header and is
part of every assertion message, so a failure can be replayed with
``RACKQC_TEST_SEED=<seed> pytest tests/diagnose``. Each plant derives its own
seed from it and from what it hides.
"""

from __future__ import annotations

import json
import os
import secrets
import zlib
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.channels import SHORT_NAMES
from rackqc.domain.product import Product, read_product
from rackqc.effects.builtin import BUILTIN_EFFECTS
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.prediction import Prediction
from rackqc.pipeline.diagnose import RunData, from_bench_run, out_of_sample_error
from rackqc.pipeline.ingest.bench_csv import read_bench_csv
from rackqc.pipeline.ingest.bench_tdms import read_bench_tdms
from rackqc.pipeline.ingest.calypso import read_calypso
from rackqc.pipeline.ingest.dfq import read_dfq
from rackqc.sample_data.plant import generate_plant

from diagnoseplant import diagnosis_store  # noqa: F401 - fixture of the stored-diagnosis tests

SEED_VAR = "RACKQC_TEST_SEED"
SESSION_SEED = int(os.environ[SEED_VAR]) if os.environ.get(SEED_VAR) else secrets.randbits(32)
#: The issue's tolerance on fitted amplitudes.
TOLERANCE = 0.15
TRUE_FIELDS = ("helix_l_deg", "helix_r_deg", "press_l_deg", "press_r_deg", "pitch_um", "overball_dev_mm")


def pytest_report_header(config):
    return f"rackqc diagnosis proof seed: {SESSION_SEED} (replay with {SEED_VAR}={SESSION_SEED})"


@dataclass
class Case:
    """One gear set's rack-drive run, as the pipeline will see it, and the truth behind it.

    rack: the geometry from the CMM report the run should use (what the
    pipeline has); exact_rack: the true geometry (what a CMM without scatter
    would report), for checks of the method itself.
    """

    gear_set: str
    run: RunData
    product: Product
    rack: RackGeometry
    exact_rack: RackGeometry
    truth: dict               # truth.json's entry of this run
    seed: int

    def prediction(self, exact: bool = False) -> Prediction:
        return AnalyticalModel(self.product).predict(self.exact_rack if exact else self.rack, self.run.kinematics)

    def label(self) -> str:
        return f"seed {self.seed} (session {SESSION_SEED}), gear set {self.gear_set}"


def plant_seed(*keys: str) -> int:
    return zlib.crc32(repr((SESSION_SEED,) + keys).encode()) & 0xFFFFFFFF


def read_cases(out: Path, seed: int) -> list[Case]:
    """Every gear set's first rack-drive run, read back with the real readers.

    Left out: the few gear sets whose CMM report flags a tooth-space position
    invalid (attribute 129): the model has no baseline for them at all, which
    the compute stage reports, and a diagnosis says (tested in test_report).
    """
    truth = json.loads((out / "truth.json").read_text(encoding="utf-8"))
    inbox = out / truth["inbox"]
    product = read_product(next((inbox / "products").glob("*.toml")))
    cases, reports = [], {}
    for serial, gs in truth["gear_sets"].items():
        run = next(r for r in gs["runs"] if r["test"] == "rack_drive" and r["attempt"] == 1)
        path = inbox / run["file"]
        bench = read_bench_tdms(path) if path.suffix == ".tdms" else read_bench_csv(path)
        if run["cmm_file"] not in reports:
            cmm = inbox / run["cmm_file"]
            reports[run["cmm_file"]] = (read_dfq(cmm) if cmm.suffix == ".dfq" else read_calypso(cmm)).values
        values = reports[run["cmm_file"]]
        mine = values[values["rack_serial"] == gs["rack_serial"]]
        # The latest measurement of the rack before the run is the one the model uses (formats.md).
        start = datetime.fromisoformat(run["start_time"])
        measured = mine.loc[mine["measured_at"] < start, "measured_at"].max()
        rack = RackGeometry.from_cmm(mine[mine["measured_at"] == measured], product)
        if not np.all(np.isfinite(rack.position_mm)):
            continue
        true = truth["racks"][gs["rack_serial"]]["true"]
        exact = RackGeometry(rack.position_mm, *(np.asarray(true[f], dtype=float) for f in TRUE_FIELDS))
        cases.append(Case(serial, from_bench_run(bench), product, rack, exact, run, seed))
    return cases


@pytest.fixture(scope="session")
def plant_cases(tmp_path_factory):
    """``plant_cases(hidden, n_sets)`` -> list of Case; one plant per request, cached for the session."""
    made: dict = {}

    def make(hidden: tuple[str, ...], n_sets: int) -> list[Case]:
        key = (tuple(hidden), n_sets)
        if key not in made:
            seed = plant_seed(*hidden, str(n_sets))
            out = tmp_path_factory.mktemp("plant_" + ("_".join(hidden) or "none"))
            generate_plant(out, n_sets, seed, hidden=hidden)
            made[key] = read_cases(out, seed)
        return made[key]

    return make


@pytest.fixture(scope="session")
def read_plant():
    """``read_plant(out_dir, seed)`` -> list of Case, for a plant a test generated itself."""
    return read_cases


@pytest.fixture(scope="session")
def seed_for():
    """``seed_for(*keys)`` -> a plant seed derived from the session seed and the keys."""
    return plant_seed


def _amplitude_errors(candidate, true: dict, tolerance: float = TOLERANCE) -> list[tuple[str, float, float]]:
    """(parameter, |fit − true|, ``tolerance`` × the effect's amplitude in that unit) per amplitude
    parameter; the amplitude in a unit is its largest |parameter| (a per-tooth pattern: its largest tooth)."""
    out = []
    for name in candidate.amplitudes:
        unit = candidate.units[name]
        peak = max(abs(true[a]) for a in candidate.amplitudes if candidate.units[a] == unit)
        out.append((name, abs(candidate.params[name] - true[name]), tolerance * peak))
    return out


def _check_out_of_sample(case, effects, d) -> None:
    """Out-of-sample RMS after adding ``effects``: within 1.5 × the floor everywhere, lower where they act."""
    baseline = case.prediction()
    before = out_of_sample_error(case.run, case.product, case.rack, baseline, [])
    after = out_of_sample_error(case.run, case.product, case.rack, baseline, list(effects))
    floors = {SHORT_NAMES[c.channel]: c.noise_floor for c in d.channels}
    for channel, value in after.items():
        assert value <= 1.5 * floors[channel], \
            f"{case.label()}: out-of-sample {channel} {value:.4g} > 1.5 × floor {floors[channel]:.4g}"
    for channel in {SHORT_NAMES[ch] for e in effects for ch in BUILTIN_EFFECTS[e].channels}:
        assert after[channel] < before[channel], \
            f"{case.label()}: out-of-sample {channel} did not fall ({before[channel]:.4g} -> {after[channel]:.4g})"


@pytest.fixture(scope="session")
def amplitude_errors():
    """``amplitude_errors(candidate, true[, tolerance])`` -> (parameter, error, allowed) per amplitude."""
    return _amplitude_errors


@pytest.fixture(scope="session")
def check_out_of_sample():
    """``check_out_of_sample(case, effects, diagnosis)``: asserts the out-of-sample fall (see its docstring)."""
    return _check_out_of_sample
