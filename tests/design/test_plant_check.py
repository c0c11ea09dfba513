"""Part 4 of issue 19: on a sample plant of a fresh seed, the yield predicted for the plant's own
scatter agrees with the yield the quality stage stored for its measured gear sets.

What this proves and what not (docs/tolerance.md, "Checked against the plant"): the sample plant's
bench is the analytical model on the true rack plus noise, so agreement shows that the scatter fit,
the class-free plant draw, the bench residual and the array checks reproduce the stored measured
verdicts, not that the analytical model is right about a real bench.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from rackqc.cli.app import app
from rackqc.design.judge import FUNCTIONAL
from rackqc.design.plant import stored_yield
from rackqc.design.tolerance import agreement, tolerance_report

#: The check's interval in standard errors: 3 (99.7 %), so that a correct prediction fails one run
#: in 370 of fresh seeds; the report itself states the 95 % interval.
Z_CHECK = 3.0

pytestmark = pytest.mark.slow


def test_predicted_plant_yield_agrees_with_the_stored_one(plant_store):
    plant = plant_store.plant()
    seed = plant_store.seed
    report = tolerance_report(plant, samples=8000, seed=seed, classes=(), shares=False)
    stored = report["plant"]["stored"]
    assert stored["judged"] >= 240, stored
    # Limits near the middle: the plant both passes and fails, so the check is not 100 % = 100 %.
    assert 0.1 < stored["yield"] < 0.9, stored
    from rackqc.design.montecarlo import Tally

    tally = Tally("plant", None, racks=report["plant"]["racks"], passed=report["plant"]["passed"],
                  failed=report["plant"]["failed"])
    check = agreement(tally, stored, z=Z_CHECK)
    assert check["agrees"], (f"seed {seed} (rerun with RACKQC_TEST_SEED={seed}): stored {stored['yield']:.3f} "
                             f"outside {check['interval']} of the prediction {report['plant']['yield']:.3f}")


def test_stored_yield_counts_the_quality_stages_flags(plant_store):
    """stored_yield reads the measured flags as the quality pages count them."""
    plant = plant_store.plant()
    frame = plant_store_frame(plant_store)
    passed = sum(all(frame[s][c] == "pass" for c in FUNCTIONAL) for s in frame)
    assert plant.stored_yield()["passed"] == passed == stored_yield(plant.gear_sets)["passed"]
    # Every judged gear set of the plant had a report: its rack is in the fit.
    assert len(plant.report_ids) == len(plant.gear_sets)
    assert np.isfinite(plant.residual).all(axis=1).sum() >= 0.95 * len(plant.gear_sets)


@pytest.mark.postgres
def test_postgres_gives_the_same_plant(plant_store, plant_store_pg):
    """The Monte Carlo reads racks, residuals and verdicts through the read side: the same on both
    databases, so its checks above hold for PostgreSQL too."""
    a, b = plant_store.plant(), plant_store_pg.plant()
    assert a.stored_yield() == b.stored_yield()
    assert a.gear_sets.drop(columns="cmm_report_id").equals(b.gear_sets.drop(columns="cmm_report_id"))
    for f in ("helix_l_deg", "pitch_um", "overball_dev_mm"):
        assert np.array_equal(getattr(a.racks, f), getattr(b.racks, f), equal_nan=True)
    assert np.allclose(a.residual, b.residual, equal_nan=True)


def plant_store_frame(plant_store) -> dict:
    from sqlalchemy import text

    from rackqc.db.engine import make_engine

    engine = make_engine(plant_store.db)
    try:
        with engine.connect() as conn:
            rows = conn.execute(text("SELECT gear_set_serial, check_name, status FROM quality_flags "
                                     "WHERE source = 'measured' AND gear_set_serial IS NOT NULL")).all()
    finally:
        engine.dispose()
    out: dict = {}
    for serial, check, status in rows:
        out.setdefault(serial, {})[check] = status
    return out


def test_cli_json_and_what_if(plant_store):
    result = CliRunner().invoke(app, ["tolerance", "--product", "RP7-M20", "--data", str(plant_store.data),
                                      "--db", plant_store.db, "--samples", "2000", "--seed", "3",
                                      "--what-if", "helix=6", "--multibody", "2", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert [c["class"] for c in report["classes"]] == list(range(4, 12))
    assert report["samples"] == 2000 and report["seed"] == 3
    # The multibody sample: its own verdicts on two racks, beside the analytical model's on the same racks.
    mb = report["multibody"]
    assert mb["racks"] == 2 and mb["judged"] + mb["unknown"] == 2 and 0 <= mb["same_verdict"] <= 2
    month = report["what_if"]["last_month"]
    assert month["gear_sets"] == len(plant_store.plant().last_month())
    # Of the gear sets a tighter helix limit stops, each either failed or passed the bench (or was unknown).
    assert month["scrapped_at_cmm_instead_of_bench"] + month["stopped_but_passed_bench"] <= month["stopped_at_cmm"]
    assert month["scrapped_at_cmm_instead_of_bench"] <= month["failed_at_bench"]
    # A finer helix than the plant makes never yields less than the plant (the same racks, drawn again).
    assert report["what_if"]["yield"] >= report["plant"]["yield"] - 0.02


def test_cli_messages_for_a_users_mistake(plant_store):
    runner = CliRunner()
    unknown = runner.invoke(app, ["tolerance", "--product", "NOPE", "--multibody", "0", "--data", str(plant_store.data),
                                  "--db", plant_store.db])
    assert unknown.exit_code == 2 and "product 'NOPE' is not in the store" in unknown.output
    assert "Traceback" not in unknown.output
    bad = runner.invoke(app, ["tolerance", "--product", "RP7-M20", "--data", str(plant_store.data),
                              "--db", plant_store.db, "--what-if", "overball=6"])
    assert bad.exit_code == 2 and "expected CHARACTERISTIC=CLASS" in bad.output
