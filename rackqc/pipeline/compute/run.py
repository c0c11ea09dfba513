"""The compute batch: every bench run whose inputs changed, predicted by every requested model version.

Incremental: a prediction row records the sha256 of its inputs (CMM report,
bench run, product design, model version configuration); a run whose hash is
the stored one is not computed again. Gear sets go to worker processes, here or
on a Dask cluster (:mod:`rackqc.pipeline.parallel`), which read the store read-only and
write the prediction files; this process writes every SQL row, one transaction
per gear set, after its files are in place and durable: the files of a batch of
gear sets are made durable by one sync of the series store, as ingestion does,
so no committed row points at a file a power cut could lose.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from itertools import islice

from sqlalchemy import Engine, select
from sqlalchemy.orm import Session, sessionmaker

from rackqc.db import models
from rackqc.db.engine import session_factory
from rackqc.db.series import PREDICTIONS_DIR, SeriesStore
from rackqc.pipeline.compute.inputs import RunInput, input_hash, plan_runs
from rackqc.pipeline.compute.models import REGISTRY, model_class, model_revision, unavailable
from rackqc.pipeline.compute.versions import VersionSpec, baseline, ensure_versions
from rackqc.pipeline.compute.worker import CPU_KEY, GearSetTask, Job, compute_gear_set, compute_on_worker
from rackqc.pipeline.parallel import LOCAL, executor, worker_count

#: Exit status of ``rackqc compute`` when this run wrote error rows (0: every prediction ok).
EXIT_PREDICTION_ERRORS = 4
ALL = "all"
#: Gear sets to compute from which ``workers=None`` starts a process pool: its start (~1 s) is
#: what a second core saves on ~100 gear sets of the analytical model (~20 ms CPU each).
POOL_FROM = 100
#: Gear sets per durability barrier: one sync of the series store for their prediction files,
#: then their rows; small enough that a crash redoes little.
BATCH = 16


@dataclass
class ComputeSummary:
    computed: Counter = field(default_factory=Counter)      # model version -> runs predicted ok now
    errors: list[str] = field(default_factory=list)         # messages of the error rows written now
    unchanged: int = 0                                      # (run, version) pairs whose inputs did not change
    pending: list[str] = field(default_factory=list)        # runs whose rack has no CMM report before them
    unavailable: dict[str, str] = field(default_factory=dict)   # model -> why it was not run
    unknown_serials: list[str] = field(default_factory=list)
    gear_sets: int = 0                                      # gear sets computed now
    cpu_s: Counter = field(default_factory=Counter)         # model version -> CPU seconds of its jobs now

    @property
    def exit_code(self) -> int:
        return EXIT_PREDICTION_ERRORS if self.errors else 0


def versions_for(choice: str) -> tuple[list[VersionSpec], dict[str, str]]:
    """The baseline versions of ``choice`` (a model name or "all") and the models left out, with why.

    "all" leaves out what cannot be imported; a model asked for by name must be there.
    """
    if choice == ALL:
        missing = unavailable(list(REGISTRY))
        return [baseline(name) for name in REGISTRY if name not in missing], missing
    model_class(choice)          # raises ModelUnavailable, saying why
    return [baseline(choice)], {}


def compute(engine: Engine, series: SeriesStore, specs: list[VersionSpec], serials: list[str] | None = None,
            workers: int | None = None, on_plan: Callable[[int], None] | None = None,
            on_gear_set: Callable[[str], None] | None = None, dask: str | None = None) -> ComputeSummary:
    """Predict what changed; ``on_plan(n_gear_sets)`` then ``on_gear_set(serial)`` report progress.

    workers: processes; None: one per core when there are :data:`POOL_FROM` gear sets or more
    to compute, else this process alone. dask: a scheduler's address or "local" (a LocalCluster
    of ``workers`` processes, default one per core) to compute on instead; raises
    :class:`~rackqc.pipeline.parallel.ClusterUnavailable`.
    """
    sessions = session_factory(engine)
    summary = ComputeSummary()
    for folder in (series.root / PREDICTIONS_DIR).glob("model=*"):     # each laid out as a series store
        SeriesStore(folder).remove_stale_temporaries()
    with sessions.begin() as session:
        versions = ensure_versions(session, specs)
        runs = plan_runs(session, serials)
        designs = dict(session.execute(select(models.Product.id, models.Product.design)).all())
        P = models.Prediction
        stored = {(v, r): h for v, r, h in session.execute(
            select(P.model_version_id, P.bench_run_id, P.input_hash)
            .where(P.model_version_id.in_([row.id for row in versions.values()])))}
    summary.unknown_serials = sorted(set(serials or ()) - {run.gear_set_serial for run in runs})
    tasks = _tasks(runs, specs, versions, designs, stored, summary)
    if on_plan:
        on_plan(len(tasks))
    workers = worker_count(workers, len(tasks), POOL_FROM, dask)
    names = {row.id: name for name, row in versions.items()}
    results = _results(tasks, sessions, series, engine, workers, dask)
    while batch := list(islice(results, BATCH)):
        series.sync()       # every file the batch's rows point at is on disk before the first commits
        for rows in batch:
            _write(sessions, series, rows, summary, names)
            summary.gear_sets += 1
            if on_gear_set:
                on_gear_set(rows[0]["gear_set_serial"])
    return summary


def _tasks(runs: list[RunInput], specs: list[VersionSpec], versions: dict, designs: dict, stored: dict,
           summary: ComputeSummary) -> list[GearSetTask]:
    jobs: dict[str, list[Job]] = defaultdict(list)
    revisions = {spec.model: model_revision(spec.model) for spec in specs}
    for run in runs:
        if run.cmm_report_id is None:
            summary.pending.append(f"{run.describe()}: no CMM report of rack {run.rack_serial} measured before it")
            continue
        for spec in specs:
            version = versions[spec.name]
            digest = input_hash(run, designs.get(run.product_id), spec.config(), revisions[spec.model])
            if stored.get((version.id, run.bench_run_id)) == digest:
                summary.unchanged += 1
            else:
                jobs[run.gear_set_serial].append(Job(run, version.id, spec.name, spec.model, digest, spec.effects))
    return [GearSetTask(serial, todo[0].run.product_id, designs.get(todo[0].run.product_id), tuple(todo))
            for serial, todo in jobs.items()]


def _results(tasks: list[GearSetTask], sessions: sessionmaker[Session], series: SeriesStore, engine: Engine,
             workers: int, dask: str | None) -> Iterator[list[dict]]:
    if not tasks:
        return
    if dask is None and (workers <= 1 or len(tasks) <= 1):
        for task in tasks:
            yield compute_gear_set(task, sessions, series)
        return
    store = (engine.url.render_as_string(hide_password=False), str(series.root))
    remote = dask not in (None, LOCAL)         # a scheduler's workers may write another machine's page cache
    with executor(min(workers, len(tasks)), dask, preload=["rackqc.pipeline.compute.worker"]) as pool:
        yield from pool.unordered(compute_on_worker, tasks, store, remote)


def _write(sessions: sessionmaker[Session], series: SeriesStore, rows: list[dict], summary: ComputeSummary,
           names: dict[int, str]) -> None:
    """Insert or replace the gear set's rows in one transaction; files of replaced ok rows go after it."""
    P = models.Prediction
    stale = []
    for row in rows:
        summary.cpu_s[names[row["model_version_id"]]] += row.pop(CPU_KEY, 0.0)
    with sessions.begin() as session:
        existing = {(p.model_version_id, p.bench_run_id): p for p in session.scalars(
            select(P).where(P.bench_run_id.in_({row["bench_run_id"] for row in rows})))}
        for row in rows:
            old = existing.get((row["model_version_id"], row["bench_run_id"]))
            if old is None:
                session.add(P(**row))
                continue
            if old.series_path and old.series_path != row["series_path"]:
                stale.append(old.series_path)
            for column, value in row.items():
                setattr(old, column, value)
    for path in stale:
        series.remove(path)
    for row in rows:
        if row["status"] == "ok":
            summary.computed[names[row["model_version_id"]]] += 1
        else:
            summary.errors.append(row["error"])
