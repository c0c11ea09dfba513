"""Issue 13, part 2, in the night's stored diagnosis: each baseline's diagnosis gets the other stored
baseline's prediction of the same run, on SQLite and PostgreSQL.

The plant's bench runs are made to follow the multibody model (its stored prediction's difference from
the analytical one added to the measured yoke travel and roll, whose sensor noise stays): diagnosed
against the analytical baseline, the stored report must name the model difference as model form and
conclude no physical effect for it. Its hash holds the other prediction's: a change of either
prediction makes both diagnoses of the gear set due, and the read side says the stored one is stale.
"""

from __future__ import annotations

import math

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from rackqc.config import Settings
from rackqc.pipeline.stages import run_compute, run_diagnose_stage, run_nightly
from rackqc.read import queries
from rackqc.read.database import Store
from rackqc.read.diagnosis import report_for, stored_report
from rackqc.read.explain import diagnose_serial
from rackqc.read.gearset import load_gear_set
from rackqc.sample_data.plant import generate_plant

from qualityplant import QualityStore, _one

N_SETS, SEED = 2, 23
#: The channels the model difference acts on (model_form.CHANNELS).
FOLLOWED = ("yoke_position", "rack_roll")


def _follow_multibody(store: QualityStore) -> list[str]:
    """Rewrite every stored rack-drive run so that its yoke travel and roll follow the multibody
    prediction: measured + (multibody − analytical), both the compute stage's stored predictions of
    the run. Returns the serials so changed."""
    root = Settings.load(data_dir=store.data, db=store.db).series_root
    pairs = store.frame(
        "SELECT r.gear_set_serial, r.series_path AS run, a.series_path AS an, b.series_path AS mb "
        "FROM bench_runs r JOIN predictions a ON a.bench_run_id = r.id JOIN predictions b ON b.bench_run_id = r.id "
        "JOIN model_versions va ON va.id = a.model_version_id JOIN model_versions vb ON vb.id = b.model_version_id "
        "WHERE r.test = 'rack_drive' AND va.name = 'analytical' AND vb.name = 'multibody' "
        "AND a.status = 'ok' AND b.status = 'ok'")
    for row in pairs.itertuples():
        table = pq.read_table(root / row.run)
        an, mb = pq.read_table(root / row.an), pq.read_table(root / row.mb)
        for channel in FOLLOWED:
            moved = (table[channel].to_numpy() + mb[channel].to_numpy() - an[channel].to_numpy())
            at = table.schema.get_field_index(channel)
            table = table.set_column(at, table.schema.field(at), pa.array(moved, type=table.schema.field(at).type))
        pq.write_table(table, root / row.run)
    return sorted(pairs["gear_set_serial"])


@pytest.fixture(scope="module", params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def follows_multibody(request, tmp_path_factory):
    """A clean plant after the night with both models, its bench following the multibody model."""
    from conftest import _fresh_pg_database

    out = tmp_path_factory.mktemp(f"follows_multibody_{request.param}")
    truth = generate_plant(out, N_SETS, SEED)
    urls = _fresh_pg_database() if request.param == "postgres" else _one(f"sqlite:///{out / 'rackqc.sqlite'}")
    url = next(urls)
    assert run_nightly(out / "inbox", out / "data", url, model="analytical", diagnose=False) == 0
    assert run_compute(out / "data", url, "multibody").computed["multibody"] >= N_SETS
    store = QualityStore(out / "data", url, truth)
    serials = _follow_multibody(store)
    assert serials, "no gear set has both stored predictions of its rack drive"
    summary = run_diagnose_stage(out / "data", url)
    assert not summary.errors and summary.diagnosed == {"analytical": len(serials), "multibody": len(serials)}
    yield store, serials
    urls.close()


def _read_store(store: QualityStore) -> Store:
    return Store(Settings.load(data_dir=store.data, db=store.db))


def _stored(store: QualityStore, serial: str, model: str) -> dict:
    with _read_store(store).connect() as conn:
        rows = queries.stored_diagnoses(conn, [serial], model)
    assert len(rows) == 1 and rows.iloc[0]["status"] == "ok", rows
    return rows.iloc[0]["report"]


def _model_difference(report: dict) -> list[dict]:
    return [u for u in report["unexplained"]
            if u["domain"] == "model_form" and u.get("detail", {}).get("term") == "model_difference"]


def _findings(report: dict) -> set[tuple[str, str, str]]:
    """What a report concludes: (channel, domain, term) of each unexplained finding."""
    return {(u["channel"], u["domain"], u.get("detail", {}).get("term", "")) for u in report["unexplained"]}


def test_the_stored_analytical_diagnosis_names_the_model_difference_and_no_effect(follows_multibody):
    store, serials = follows_multibody
    for serial in serials:
        report = _stored(store, serial, "analytical")
        assert report["missing"] == [], f"gear set {serial}: {report['missing']}"
        found = _model_difference(report)
        assert found, f"gear set {serial}: {_findings(report)}"
        for u in found:
            assert u["detail"]["params"]["g"] == pytest.approx(1.0, abs=0.15), (serial, u)
            assert "multibody prediction's difference" in u["description"]


def test_the_recomputed_diagnoses_are_the_stored_ones(follows_multibody):
    """``rackqc diagnose --serial S --recompute`` and the Diagnose page's recompute pass the other
    model's stored prediction as the stage does: the same conclusions and model-form findings."""
    store, serials = follows_multibody
    serial = serials[0]
    read = _read_store(store)
    for model in ("analytical", "multibody"):
        stored = _stored(store, serial, model)
        computed = diagnose_serial(read, serial, model, recompute=True)
        assert computed.stored_at is None     # diagnosed now, not read back
        assert computed.report["missing"] == stored["missing"], model
        assert _findings(computed.report) == _findings(stored), model
        for got, want in zip(computed.report["unexplained"], stored["unexplained"]):
            assert math.isclose(got["fraction_of_residual"], want["fraction_of_residual"], rel_tol=1e-6)
    page = report_for_recomputed(read, serial)
    assert page["missing"] == _stored(store, serial, "analytical")["missing"]
    assert _findings(page) == _findings(_stored(store, serial, "analytical")) and _model_difference(page)


def report_for_recomputed(read: Store, serial: str) -> dict:
    """The Diagnose page's own diagnosis of the gear set (what it computes when the stored one is stale)."""
    from rackqc.read.diagnosis import diagnosis_report

    return diagnosis_report(load_gear_set(read, serial))


def test_a_changed_prediction_makes_both_diagnoses_due_and_the_stored_one_stale(follows_multibody):
    store, serials = follows_multibody
    serial = serials[0]
    read = _read_store(store)
    view = load_gear_set(read, serial)
    for model in ("analytical", "multibody"):
        current = stored_report(read, view, model)
        assert current is not None and current.current and not current.stale, (model, current and current.stale)
    report, source = report_for(read, view)
    assert source.current and report == _stored(store, serial, "analytical")     # read, not recomputed
    assert diagnose_serial(read, serial, "analytical").stored_at is not None

    again = run_diagnose_stage(store.data, store.db)
    assert again.gear_sets == 0 and again.unchanged == 2 * len(serials)

    # The multibody prediction's inputs change (a new model code, a new CMM report): its hash does.
    where = ("WHERE bench_run_id = (SELECT bench_run_id FROM diagnoses WHERE gear_set_serial = :s LIMIT 1) "
             "AND model_version_id = (SELECT id FROM model_versions WHERE name = 'multibody')")
    old = store.frame(f"SELECT input_hash FROM predictions {where}", {"s": serial})["input_hash"].iloc[0]
    store.frame(f"UPDATE predictions SET input_hash = 'changed' {where}", {"s": serial})
    try:
        stale = stored_report(read, view, "analytical")
        assert not stale.current and "the other model's prediction" in stale.stale
        assert diagnose_serial(read, serial, "analytical").stored_at is None      # diagnosed again
        redone = run_diagnose_stage(store.data, store.db)
        assert redone.gear_sets == 1 and redone.diagnosed == {"analytical": 1, "multibody": 1}, redone
        assert stored_report(read, view, "analytical").current
    finally:
        store.frame(f"UPDATE predictions SET input_hash = :h {where}", {"s": serial, "h": old})
        run_diagnose_stage(store.data, store.db)


def test_a_gear_set_with_one_stored_baseline_is_diagnosed_alone(follows_multibody):
    """Without the multibody prediction the analytical diagnosis has no model-difference term, and
    its hash says "none" for the other prediction: the read side still finds it current."""
    store, serials = follows_multibody
    serial = serials[-1]
    where = ("WHERE bench_run_id = (SELECT bench_run_id FROM diagnoses WHERE gear_set_serial = :s LIMIT 1) "
             "AND model_version_id = (SELECT id FROM model_versions WHERE name = 'multibody')")
    store.frame(f"UPDATE predictions SET status = 'error' {where}", {"s": serial})
    try:
        summary = run_diagnose_stage(store.data, store.db, serials=[serial])
        assert summary.diagnosed == {"analytical": 1} and summary.removed == 1, summary
        report = _stored(store, serial, "analytical")
        assert not _model_difference(report)
        read = _read_store(store)
        assert stored_report(read, load_gear_set(read, serial), "analytical").current
    finally:
        store.frame(f"UPDATE predictions SET status = 'ok' {where}", {"s": serial})
        run_diagnose_stage(store.data, store.db)
    assert _model_difference(_stored(store, serial, "analytical"))
