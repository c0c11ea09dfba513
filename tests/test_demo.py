"""`rackqc demo` (the README's first command) on the committed demo plant."""

from sqlalchemy import func, select

from rackqc.cli.demo import run_demo
from rackqc.db import models
from rackqc.db.engine import make_engine, session_factory


def test_the_demo_predicts_every_bench_run_of_its_plant(monkeypatch, tmp_path):
    # A checkout stamps the committed files now; a CALYPSO report without its header is dated
    # by its file time, and must still come before its rack's bench runs.
    monkeypatch.delenv("RACKQC_DB", raising=False)
    monkeypatch.chdir(tmp_path)
    assert run_demo(tmp_path / "data") == 0
    sessions = session_factory(make_engine(f"sqlite:///{tmp_path / 'data' / 'rackqc.sqlite'}"))
    with sessions() as session:
        runs = session.scalar(select(func.count()).select_from(models.BenchRun))
        ok = session.scalar(select(func.count()).select_from(models.Prediction)
                            .where(models.Prediction.status == "ok"))
    assert runs == 60 and ok == runs
