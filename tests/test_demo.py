"""`rackqc demo` (the README's first command) on the committed demo plant."""

from sqlalchemy import func, select

from rackqc.cli.demo import run_demo
from rackqc.db import models
from rackqc.db.engine import make_engine, session_factory


def test_the_demo_predicts_and_diagnoses_every_gear_set_with_both_models(monkeypatch, tmp_path):
    # A checkout stamps the committed files now; a CALYPSO report without its header is dated
    # by its file time, and must still come before its rack's bench runs.
    monkeypatch.delenv("RACKQC_DB", raising=False)
    monkeypatch.chdir(tmp_path)
    assert run_demo(tmp_path / "data") == 0
    sessions = session_factory(make_engine(f"sqlite:///{tmp_path / 'data' / 'rackqc.sqlite'}"))
    P, V, D = models.Prediction, models.ModelVersion, models.Diagnosis
    with sessions() as session:
        runs = session.scalar(select(func.count()).select_from(models.BenchRun))
        ok = dict(session.execute(select(V.name, func.count()).join(P, P.model_version_id == V.id)
                                  .where(P.status == "ok").group_by(V.name)).all())
        rack_driven = set(session.scalars(select(models.BenchRun.gear_set_serial)
                                          .where(models.BenchRun.test == "rack_drive")))
        diagnosed = session.execute(select(D.gear_set_serial, V.name, D.status)
                                    .join(V, V.id == D.model_version_id)).all()
    # Both models predict every bench run, and every gear set has its stored diagnosis against each.
    assert runs == 60 and ok == {"analytical": runs, "multibody": runs}
    assert sorted(diagnosed) == sorted((serial, model, "ok") for serial in rack_driven
                                       for model in ("analytical", "multibody"))
