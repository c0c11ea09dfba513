"""The compute and diagnosis stages on a Dask cluster: the results of the local process pool.

A LocalCluster of 2 single-threaded worker processes stands for a cluster; its
task stream shows the gear sets really ran on both workers, not in this process.
"""

from __future__ import annotations

import json
import shutil
import socket
from pathlib import Path

import pandas as pd
import pytest
from distributed import Client, LocalCluster, get_task_stream
from sqlalchemy import select, update
from typer.testing import CliRunner

from rackqc.cli import app
from rackqc.db import models
from rackqc.db.engine import make_engine, session_factory
from rackqc.pipeline import parallel
from rackqc.pipeline.stages import run_diagnose_stage
from rackqc.read import queries
from rackqc.read.explain import diagnose_all, model_errors, open_read_only, population_summary
from rackqc.sample_data.plant import generate_plant

from computeplant import Store

MULTIBODY_SETS = ["GS26-00001"]                 # the multibody model takes ~1 s CPU a run of this plant
HIDDEN = ("pinion_runout",)                      # so the diagnosis has an effect to find


@pytest.fixture(scope="module")
def cluster():
    with parallel.local_cluster(2) as local, Client(local, set_as_default=False) as client:
        yield client


def address(client: Client) -> str:
    return client.scheduler_info()["address"]


def errors_by_version(store: Store) -> pd.DataFrame:
    """``rackqc models``: each version's ok and error rows and population error."""
    read_only = open_read_only(store.data, store.db)
    try:
        return model_errors(read_only)
    finally:
        read_only.engine.dispose()


def invoke(*args: str):
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "400"})


def compute_all(store: Store, **where) -> None:
    """The analytical model on every gear set, then the multibody model on one (one task a gear set each)."""
    assert store.compute("analytical", **where).computed == {"analytical": 12}
    assert store.compute("multibody", serials=MULTIBODY_SETS, **where).computed == {"multibody": 2}


def ran_on(stream: list[dict], name: str) -> dict[str, int]:
    """How many tasks of the function ``name`` each worker ran."""
    workers: dict[str, int] = {}
    for task in stream:
        if task["key"].startswith(name):
            workers[task["worker"]] = workers.get(task["worker"], 0) + 1
    return workers


def test_two_dask_workers_store_what_the_process_pool_stores(inbox, store, cluster):
    store.ingest(inbox)
    compute_all(store, workers=2)
    pool_rows, pool_frames = store.predictions()
    pool_errors = errors_by_version(store)
    store.forget_predictions()

    with get_task_stream(cluster) as stream:
        compute_all(store, dask=address(cluster))
    dask_rows, dask_frames = store.predictions()

    assert ran_on(stream.data, "compute_on_worker").keys() == set(cluster.scheduler_info()["workers"])
    assert sum(ran_on(stream.data, "compute_on_worker").values()) == 6 + len(MULTIBODY_SETS)
    assert dask_rows == pool_rows and len(dask_rows) == 14
    assert dask_frames.keys() == pool_frames.keys()
    for key, frame in pool_frames.items():
        pd.testing.assert_frame_equal(dask_frames[key], frame)
    pd.testing.assert_frame_equal(errors_by_version(store), pool_errors)


@pytest.fixture(scope="module")
def hidden_plant(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dask_plant")
    generate_plant(out, n_sets=6, seed=11, hidden=HIDDEN)
    return out


@pytest.fixture
def hidden_inbox(hidden_plant, tmp_path) -> Path:
    """A copy of the plant's inbox for one test: ingest moves the files it stored out of the inbox."""
    return Path(shutil.copytree(hidden_plant / "inbox", tmp_path / "inbox"))


def test_diagnose_all_on_dask_is_the_population_of_the_process_pool(hidden_inbox, tmp_path, cluster):
    store = Store(tmp_path / "data", f"sqlite:///{tmp_path / 'rackqc.sqlite'}")
    store.ingest(hidden_inbox)
    read_only = open_read_only(store.data, store.db)

    here = diagnose_all(read_only, workers=1)
    pool = diagnose_all(read_only, workers=2)
    with get_task_stream(cluster) as stream:
        on_dask = diagnose_all(read_only, dask=address(cluster))

    assert len(ran_on(stream.data, "diagnose_on_worker")) == 2          # both workers had gear sets
    assert len(pool[0]) == 6 and pool[1] == []
    assert as_json(on_dask) == as_json(pool)                            # every report, in serial order
    # This process may run BLAS on more threads than a worker: the fits agree to their tolerance only.
    assert [r["missing"] for r in here[0]] == [r["missing"] for r in pool[0]]
    assert any("pinion_runout" in r["missing"] for r in pool[0]), "the hidden runout is found"

    args = ["diagnose", "--all", "--json", "--by", "station", "--data", str(store.data), "--db", store.db]
    local = invoke(*args, "--dask", "local", "--workers", "2")
    assert local.exit_code == 0, local.output
    assert as_json(json.loads(local.stdout)) == as_json({**population_summary(pool[0], "station"), "skipped": 0})


def stored_diagnoses(store: Store) -> pd.DataFrame:
    """Every gear set's stored diagnoses as the read side gives them (``queries.stored_diagnoses``),
    the reports as JSON text."""
    read_only = open_read_only(store.data, store.db)
    try:
        with read_only.connect() as conn:
            frame = queries.stored_diagnoses(conn, store.scalars(select(models.GearSet.serial)))
    finally:
        read_only.engine.dispose()
    return frame.assign(report=frame["report"].map(as_json))


def test_the_nightly_diagnosis_stage_on_dask_stores_what_the_process_pool_stores(hidden_inbox, tmp_path, cluster):
    store = Store(tmp_path / "data", f"sqlite:///{tmp_path / 'rackqc.sqlite'}")
    store.ingest(hidden_inbox)
    store.compute("analytical")
    pool = run_diagnose_stage(store.data, store.db, workers=2)
    pool_rows = stored_diagnoses(store)
    engine = make_engine(store.db)
    with session_factory(engine).begin() as session:      # every input "changed": all are diagnosed again
        session.execute(update(models.Diagnosis).values(input_hash="stale"))
    engine.dispose()

    with get_task_stream(cluster) as stream:
        on_dask = run_diagnose_stage(store.data, store.db, dask=address(cluster))

    assert ran_on(stream.data, "diagnose_on_worker").keys() == set(cluster.scheduler_info()["workers"])
    assert pool.gear_sets == on_dask.gear_sets == 6 and not on_dask.errors
    assert len(pool_rows) == 6 and set(pool_rows["status"]) == {"ok"}
    pd.testing.assert_frame_equal(stored_diagnoses(store), pool_rows)
    assert any(HIDDEN[0] in missing for missing in pool_rows["missing"]), "the hidden runout is concluded"


def as_json(data) -> str:
    """Data as JSON text, to compare: NaN is not equal to itself, its JSON text is."""
    return json.dumps(data, sort_keys=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_a_clear_error_and_stores_nothing(inbox, tmp_path, monkeypatch):
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT_S", 1.0)
    store = Store(tmp_path / "data", f"sqlite:///{tmp_path / 'rackqc.sqlite'}")
    store.ingest(inbox)
    address = f"tcp://127.0.0.1:{free_port()}"       # nothing listens there

    result = invoke("compute", "--dask", address, "--data", str(store.data), "--db", store.db)

    assert result.exit_code == 1
    assert f"cannot reach the Dask scheduler at '{address}' within 1 s" in result.stderr
    assert store.rows() == {}

    diagnosis = invoke("diagnose", "--all", "--dask", address, "--data", str(store.data), "--db", store.db)
    assert diagnosis.exit_code == 1 and "cannot reach the Dask scheduler" in diagnosis.stderr


def test_a_scheduler_without_workers_is_a_clear_error(inbox, tmp_path, monkeypatch):
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT_S", 1.0)
    store = Store(tmp_path / "data", f"sqlite:///{tmp_path / 'rackqc.sqlite'}")
    store.ingest(inbox)
    with LocalCluster(n_workers=0, processes=True, dashboard_address=None) as empty:
        result = invoke("compute", "--dask", empty.scheduler_address, "--data", str(store.data), "--db", store.db)

    assert result.exit_code == 1
    assert "has no worker after 1 s" in result.stderr and "dask worker" in result.stderr
    assert store.rows() == {}
