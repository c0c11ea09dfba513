"""Issue 13, part 6: the effect context's baseline is the model's own prediction.

The bench files' zeros of roll and yoke are arbitrary; the pages show predictions shifted onto
the measurement (``gearset.align``), but an effect that multiplies the baseline must see the
model's own numbers, or it multiplies the file's zero too. Checked through the read side (the
store, ``rackqc diagnose``'s own ``diagnose_serial``) on a plant whose roll follows the prediction
with a gain that changes along the stroke, fitted by that effect written as a plug-in.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rackqc.config import Settings
from rackqc.physics.analytical import AnalyticalModel
from rackqc.pipeline.diagnose import diagnose
from rackqc.read.database import Store
from rackqc.read.diagnosis import model_baseline, run_data
from rackqc.read.explain import diagnose_serial
from rackqc.read.gearset import load_gear_set
from rackqc.sample_data.plant import generate_plant

from dashboard_store import ingest_copy

N_SETS = 3
#: The outside effect written as a plug-in, as an engineer would (19 lines; tests/data/plugins).
PLUGIN = (Path(__file__).parents[1] / "data" / "plugins" / "roll_gain_along_stroke.py").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def gain_store(tmp_path_factory, seed_for):
    out = tmp_path_factory.mktemp("gain_plant")
    seed = seed_for("baseline_zero")
    truth = generate_plant(out, N_SETS, seed, hidden=("roll_gain_along_stroke",))
    data = ingest_copy(out / "inbox", out / "data", f"sqlite:///{out / 'rackqc.sqlite'}")
    plugin = out / "roll_gain.py"
    plugin.write_text(PLUGIN, encoding="utf-8")
    store = Store(Settings.load(data_dir=data, db=f"sqlite:///{out / 'rackqc.sqlite'}"))
    yield store, truth, plugin, seed
    store.engine.dispose()


def test_the_baseline_effects_see_is_the_models_own_prediction(gain_store):
    store, truth, _, seed = gain_store
    serial = sorted(truth["gear_sets"])[0]
    view = load_gear_set(store, serial)
    run = view.runs["rack_drive"]
    own = AnalyticalModel(view.product).predict(view.rack, run.kinematics).channels()
    baseline = model_baseline(view)
    for channel in ("yoke_position", "rack_roll"):
        np.testing.assert_array_equal(baseline[channel], own[channel], err_msg=f"seed {seed}, {serial} {channel}")
        # The pages' prediction is that one moved onto the file's zero: one constant, not zero.
        shift = run.predictions["analytical"][channel] - own[channel]
        assert np.nanstd(shift) < 1e-9 and abs(np.nanmean(shift)) > 1e-6, f"seed {seed}, {serial} {channel}"


# The residual it leaves is graded against what the true gain leaves of the same run (below). It
# was against the CMM's floor before, which no fit can reach when the bench multiplies the CMM's
# error by (1 + g) too, and so the test failed on 5 of 10 session seeds (11-111) and was xfail.
# What remains by chance: coloured noise seen on the roll where there is none (about one white run
# in ten, docs/diagnosis.md "Coloured noise told from white") weighs this slow term down, and one
# gear set of 30 (session seed 31: ΔBIC −64.8, −3.5 weighed) left it unconcluded; that may happen
# to one gear set of a plant's three, for that reason and no other.
# Two further ways it failed on fresh plants, both fixed: the generic gain along the stroke took the
# finding from this plug-in, which ΔBIC charged for its unused constant part g0 (plant seed 4087896215,
# GS26-00003; now diagnosis.physics_first), and the test graded the run it diagnosed, a gear set's
# latest, against its first attempt's truth (plant seed 88, GS26-00002). 32 fresh plants of 3 gear
# sets passed after (docs/diagnosis.md, "Model form").
def test_a_gain_plugin_fits_the_gain_and_leaves_the_floor(gain_store):
    """With the file's zero multiplied too, g1 × offset leaves a ramp of ~0.004° p-p on the roll."""
    store, truth, plugin, seed = gain_store
    weighed_down = []
    for serial, gs in sorted(truth["gear_sets"].items()):
        report = diagnose_serial(store, serial, plugins=[plugin]).report
        label = f"seed {seed}, {serial}"
        view = load_gear_set(store, serial)
        full = diagnose(run_data(view), view.product, view.rack, model_baseline(view), plugins=[plugin]).to_dict()
        fit = next(c for c in full["candidates"] if c["effect"] == "roll_gain_along_stroke")
        if report["missing"] == [] and any("explained by coloured sensor noise" in p for p in fit["problems"]):
            weighed_down.append(f"{label}: {fit['problems']}")
            continue
        assert report["missing"] == ["roll_gain_along_stroke"], f"{label}: {json.dumps(report['missing'])}"
        # The full report (the --json contract has no stderr): the gain within 4 of its standard errors.
        # The run diagnosed is the gear set's latest rack-drive run: a re-test has its own gain and noise.
        true = max((r for r in gs["runs"] if r["test"] == "rack_drive"), key=lambda r: r["attempt"])
        g1 = true["effects"]["roll_gain_along_stroke"]["g1"]
        assert abs(fit["params"]["g1"] - g1) <= 4 * fit["stderr"]["g1"], f"{label}: {fit['params']} vs {g1}"
        roll = full["channels"]["roll"]
        # Graded against the generator's truth: what the true gain leaves of this very run. The bench
        # follows (1 + g)·(the true rack's roll), so the CMM's error of the baseline is multiplied by
        # (1 + g) too (up to 1.5×), and no fit can leave only the CMM's unscaled floor.
        run = run_data(view)
        s = np.asarray(run.kinematics.rack_position_mm, float)
        achievable = np.nanstd(run.measured["rack_roll"]
                               - (1 + g1 * s / np.nanmax(np.abs(s))) * np.asarray(model_baseline(view)["rack_roll"]))
        assert roll["rms_after"] <= 1.2 * achievable, f"{label}: roll after {roll}, the true gain leaves {achievable:.3g}"
        # ... and the roll sensor noise σ the station really has.
        sigma = true["noise"]["rack_roll"]
        assert roll["sensor_noise"] == pytest.approx(sigma, rel=0.2), f"{label}: {roll} vs σ {sigma}"
    assert len(weighed_down) <= 1, weighed_down
