"""The diagnosis stage on SQLite and PostgreSQL: every gear set's stored diagnosis is the read
side's diagnosis of the same run and baseline, reruns only what changed, a failure is an error
row naming the gear set, and the prevalence queries 11-14 of docs/queries.md count what the
tables hold."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from rackqc.config import Settings
from rackqc.pipeline.diagnose import Diagnosis
from rackqc.pipeline.stages import run_compute, run_diagnose_stage
from rackqc.read import queries
from rackqc.read.database import Store
from rackqc.read.explain import diagnose_serial

from diagnoseplant import HIDDEN, N_SETS
from querydoc import assert_same_rows, documented_queries

DIAGNOSIS_QUERIES = (11, 12, 13, 14)
#: Query number -> the diagnoses column it groups by.
GROUP_OF = {11: "tested_on", 12: "station", 13: "batch", 14: "pinion_lot"}


def _close(got, want, path="report") -> None:
    """Equal data, floats to 1e-9 relative (a fit's last digits may follow the BLAS thread count)."""
    if isinstance(want, dict):
        assert set(got) == set(want), path
        for key in want:
            _close(got[key], want[key], f"{path}.{key}")
    elif isinstance(want, list):
        assert len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want)):
            _close(g, w, f"{path}[{i}]")
    elif isinstance(want, float) and isinstance(got, float):
        assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12), (path, got, want)
    else:
        assert got == want, (path, got, want)


def _store(store) -> Store:
    return Store(Settings.load(data_dir=store.data, db=store.db))


def _stored(store, serials=None) -> pd.DataFrame:
    with _store(store).connect() as conn:
        serials = serials or list(store.truth["gear_sets"])
        return queries.stored_diagnoses(conn, serials)


def test_every_gear_set_has_the_read_sides_diagnosis_stored(diagnosis_store):
    stored = _stored(diagnosis_store)
    assert sorted(stored["gear_set_serial"]) == sorted(diagnosis_store.truth["gear_sets"])   # each one, once
    assert set(stored["model_version"]) == {"analytical"} and set(stored["status"]) == {"ok"}
    store = _store(diagnosis_store)
    for row in stored.itertuples():
        computed = diagnose_serial(store, row.gear_set_serial, "analytical", recompute=True)
        assert computed.baseline_source == "stored" and computed.stored_at is None   # diagnosed now
        _close(row.report, computed.report)
        assert Diagnosis.from_json(row.report).missing == tuple(row.missing)


def test_the_command_reads_the_stored_diagnosis_while_its_inputs_are_current(diagnosis_store, tmp_path,
                                                                             monkeypatch):
    """``rackqc diagnose --serial`` answers from the night's row (no statistics imported) as long as
    the hash of its inputs is the one the stage would compute now; a changed CMM uncertainty in the
    configuration or a plug-in makes it diagnose again."""
    serial = sorted(diagnosis_store.truth["gear_sets"])[0]
    row = _stored(diagnosis_store, [serial]).iloc[0]
    store = _store(diagnosis_store)
    answer = diagnose_serial(store, serial, "analytical")
    assert answer.stored_at is not None and answer.report == row.report
    toml = tmp_path / "rackqc.toml"
    toml.write_text("[cmm_uncertainty]\nHELIX = 0.009\n", encoding="utf-8")
    monkeypatch.setenv("RACKQC_CONFIG", str(toml))
    changed = _store(diagnosis_store)
    assert changed.settings.cmm_uncertainty()["HELIX"] == 0.009
    assert diagnose_serial(changed, serial, "analytical").stored_at is None


def test_the_hidden_runout_is_stored_with_its_parameters(diagnosis_store):
    effects = diagnosis_store.frame(
        "SELECT d.gear_set_serial, e.effect, e.channels, e.params, e.units, d.n_missing FROM diagnosis_effects e "
        "JOIN diagnoses d ON d.id = e.diagnosis_id")
    stored = _stored(diagnosis_store).set_index("gear_set_serial")
    # The effect rows are exactly each report's conclusions.
    for serial, mine in effects.groupby("gear_set_serial"):
        assert sorted(mine["effect"]) == sorted(stored.loc[serial, "missing"])
        assert (mine["n_missing"] == len(mine)).all()
    runout = effects[effects["effect"] == HIDDEN[0]]
    assert len(runout) >= N_SETS - 1, effects      # the plant hides it in every run
    for row in runout.itertuples():
        runs = diagnosis_store.truth["gear_sets"][row.gear_set_serial]["runs"]
        truth = [r for r in runs if r["test"] == "rack_drive"][-1]["effects"][HIDDEN[0]]
        params = json.loads(row.params) if isinstance(row.params, str) else row.params   # SQLite: JSON text
        assert params["e"] == pytest.approx(truth["e"], rel=0.25), (row.gear_set_serial, params, truth)
        assert row.channels == "yoke"


def test_a_rerun_diagnoses_only_what_changed(diagnosis_store):
    before = _stored(diagnosis_store)
    again = run_diagnose_stage(diagnosis_store.data, diagnosis_store.db)
    assert again.gear_sets == 0 and again.unchanged == N_SETS and not again.errors
    # A stale hash stands for any input that changed (report, run, design, model, effects).
    serial = before["gear_set_serial"].iloc[0]
    diagnosis_store.frame("UPDATE diagnoses SET input_hash = 'stale' WHERE gear_set_serial = :s", {"s": serial})
    redone = run_diagnose_stage(diagnosis_store.data, diagnosis_store.db)
    assert redone.gear_sets == 1 and redone.unchanged == N_SETS - 1
    after = _stored(diagnosis_store)
    _close(after["report"].tolist(), before["report"].tolist())


def test_a_gear_set_that_cannot_be_diagnosed_is_an_error_row_naming_it(diagnosis_store):
    serial = sorted(diagnosis_store.truth["gear_sets"])[1]
    path = diagnosis_store.frame("SELECT p.id, p.series_path FROM predictions p JOIN diagnoses d "
                                 "ON d.prediction_id = p.id WHERE d.gear_set_serial = :s", {"s": serial})
    pid, real = int(path["id"].iloc[0]), path["series_path"].iloc[0]
    diagnosis_store.frame("UPDATE predictions SET series_path = 'predictions/gone.parquet' WHERE id = :i", {"i": pid})
    diagnosis_store.frame("UPDATE diagnoses SET input_hash = 'stale' WHERE gear_set_serial = :s", {"s": serial})
    try:
        summary = run_diagnose_stage(diagnosis_store.data, diagnosis_store.db)
        row = _stored(diagnosis_store, [serial]).iloc[0]
    finally:
        diagnosis_store.frame("UPDATE predictions SET series_path = :p WHERE id = :i", {"p": real, "i": pid})
        diagnosis_store.frame("UPDATE diagnoses SET input_hash = 'stale' WHERE gear_set_serial = :s", {"s": serial})
        run_diagnose_stage(diagnosis_store.data, diagnosis_store.db)
    assert summary.gear_sets == 1 and len(summary.errors) == 1
    assert row["status"] == "error" and row["report"] is None
    assert serial in row["error"] and "baseline analytical" in row["error"] and "gone.parquet" in row["error"]
    assert _stored(diagnosis_store, [serial]).iloc[0]["status"] == "ok"     # restored by the rerun


def test_the_stored_diagnosis_against_the_multibody_model_is_the_read_sides(diagnosis_store):
    if not diagnosis_store.db.startswith("sqlite"):
        pytest.skip("one database is enough for the slow model: the stage's code is the same")
    serial = min(diagnosis_store.truth["gear_sets"])
    try:
        computed = run_compute(diagnosis_store.data, diagnosis_store.db, "multibody", serials=[serial])
        assert computed.computed["multibody"] >= 1
        summary = run_diagnose_stage(diagnosis_store.data, diagnosis_store.db, serials=[serial])
        # The analytical diagnosis is due again too: the multibody prediction now competes in it.
        assert summary.diagnosed == {"multibody": 1, "analytical": 1} and summary.unchanged == 0
        stored = _stored(diagnosis_store, [serial]).set_index("model_version")
        for model in ("multibody", "analytical"):
            read = diagnose_serial(_store(diagnosis_store), serial, model, recompute=True)
            assert read.baseline_source == "stored"
            _close(stored.loc[model, "report"], read.report)
    finally:     # leave the plant analytical-only, as the other tests expect
        diagnosis_store.frame("DELETE FROM diagnosis_effects WHERE diagnosis_id IN (SELECT d.id FROM diagnoses d "
                              "JOIN model_versions v ON v.id = d.model_version_id WHERE v.name = 'multibody')")
        diagnosis_store.frame("DELETE FROM diagnoses WHERE model_version_id IN "
                              "(SELECT id FROM model_versions WHERE name = 'multibody')")
        diagnosis_store.frame("DELETE FROM predictions WHERE model_version_id IN "
                              "(SELECT id FROM model_versions WHERE name = 'multibody')")
        run_diagnose_stage(diagnosis_store.data, diagnosis_store.db, serials=[serial])   # analytical alone again


# --- the documented prevalence queries, against pandas over the base tables ---------------------

def _prevalence(store, column: str) -> pd.DataFrame:
    """Per analytical-baseline group: every effect concluded anywhere, gear sets diagnosed, missing, fraction."""
    d = store.table("diagnoses")
    versions = store.table("model_versions").rename(columns={"id": "model_version_id", "name": "model_version"})
    d = d[d["status"] == "ok"].merge(versions[["model_version_id", "model_version"]])
    d = d[d["model_version"] == "analytical"]
    if column == "pinion_lot":     # the diagnosis stage leaves its own NULL: the gear set's, from its bench logs
        lots = store.table("gear_sets").set_index("serial")["pinion_lot"]
        d[column] = d[column].where(d[column].notna(), d["gear_set_serial"].map(lots))
    d[column] = [("(none)" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v)) for v in d[column]]
    e = store.table("diagnosis_effects").merge(d[["id", column]].rename(columns={"id": "diagnosis_id"}))
    diagnosed = d.groupby(column).size().rename("n_diagnosed").reset_index()
    found = e.groupby([column, "effect"]).size().rename("n_missing").reset_index()
    out = diagnosed.merge(pd.DataFrame({"effect": sorted(e["effect"].unique())}), how="cross")
    out = out.merge(found, how="left").fillna({"n_missing": 0})
    out["prevalence"] = out["n_missing"] / out["n_diagnosed"]
    return out[[column, "effect", "n_diagnosed", "n_missing", "prevalence"]]


def test_the_document_has_the_prevalence_queries():
    assert set(DIAGNOSIS_QUERIES) <= set(documented_queries())


@pytest.mark.parametrize("number", DIAGNOSIS_QUERIES)
def test_documented_prevalence_query_matches_pandas(diagnosis_store, number):
    got = diagnosis_store.frame(documented_queries()[number])
    assert_same_rows(got, _prevalence(diagnosis_store, GROUP_OF[number]))


def test_the_pinion_lot_query_has_a_group_per_lot_of_the_bench_logs(diagnosis_store):
    got = diagnosis_store.frame(documented_queries()[14])
    lots = {info["pinion_lot"] for info in diagnosis_store.truth["gear_sets"].values()}
    assert len(lots) >= 2 and set(got["pinion_lot"]) == lots       # no "(none)": every bench log names its lot
    sizes = got.groupby("pinion_lot")["n_diagnosed"].first().to_dict()
    truth = pd.Series({s: i["pinion_lot"] for s, i in diagnosis_store.truth["gear_sets"].items()})
    assert sizes == truth.value_counts().to_dict()
    # The stage writes each diagnosis's own lot (the gear set's), so SQL over diagnoses alone groups by it.
    own = diagnosis_store.frame("SELECT gear_set_serial, pinion_lot FROM diagnoses")
    assert dict(zip(own["gear_set_serial"], own["pinion_lot"])) == truth[list(own["gear_set_serial"])].to_dict()


@pytest.mark.parametrize("by", [*GROUP_OF.values(), None])
def test_the_read_sides_prevalence_is_the_views(diagnosis_store, by):
    with _store(diagnosis_store).connect() as conn:
        got = queries.effect_prevalence(conn, by)
    if by is None:
        want = _prevalence(diagnosis_store, "station")
        want = want.groupby("effect", as_index=False)[["n_diagnosed", "n_missing"]].sum()
        want.insert(0, "all", "all")
        want["prevalence"] = want["n_missing"] / want["n_diagnosed"]
    else:
        want = _prevalence(diagnosis_store, by)
    assert_same_rows(got, want)


def test_a_read_only_database_stops_the_stage_naming_it_and_changes_nothing(diagnosis_store):
    if diagnosis_store.db.startswith("sqlite"):
        pytest.skip("a read-only SQLite store needs a read-only mount: tests/reliability/test_store_faults.py")
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    from rackqc.pipeline.faults import StorageFault

    url = make_url(diagnosis_store.db)
    server = create_engine(url.set(database="postgres"), isolation_level="AUTOCOMMIT")   # outside the database

    def read_only(on: str) -> None:
        with server.connect() as conn:
            conn.execute(text(f'ALTER DATABASE "{url.database}" SET default_transaction_read_only = {on}'))

    diagnosis_store.frame("UPDATE diagnoses SET input_hash = 'stale'")      # every gear set due
    before = diagnosis_store.frame("SELECT * FROM diagnoses ORDER BY id")
    read_only("on")
    try:
        with pytest.raises(StorageFault) as fault:
            run_diagnose_stage(diagnosis_store.data, diagnosis_store.db)
    finally:
        read_only("off")
        server.dispose()
    name = url.database
    message = str(fault.value)
    assert name in message and "the database is read-only" in message and "diagnoses the gear sets left" in message
    pd.testing.assert_frame_equal(diagnosis_store.frame("SELECT * FROM diagnoses ORDER BY id"), before)
    assert run_diagnose_stage(diagnosis_store.data, diagnosis_store.db).gear_sets == N_SETS
