"""Each stage of the nightly job as a function from configuration to its summary.

Nothing here prints: each stage returns its summary, and the night hands each one to
``on_summary`` as soon as its stage ends, so that the command line can print it
(rackqc.cli.console). The CLI only parses flags and calls these; tests call them directly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from rich.progress import Progress

from rackqc.config import Settings
from rackqc.db.engine import make_engine, session_factory, upgrade
from rackqc.db.series import SeriesStore
from rackqc.pipeline.faults import describe, remove_unreferenced_predictions, storage_faults
from rackqc.pipeline.ingest.keymap import KeyMap
from rackqc.pipeline.ingest.run import Destinations, IngestSummary, ingest_inbox, remove_uncommitted_samples
from rackqc.pipeline.ingest.safety import refuse_store_inside


def open_store(data: Path | None = None, db: str | None = None):
    """Settings, a migrated engine, a session factory and the series store."""
    settings = Settings.load(data_dir=data, db=db)
    engine = make_engine(settings.db_url)
    upgrade(engine)
    return settings, engine, session_factory(engine), SeriesStore(settings.series_root)


def run_ingest(inbox: Path, data: Path | None, db: str | None,
               progress: Callable[[], Progress] | None = None, workers: int | None = None,
               settle_s: float | None = None) -> IngestSummary:
    """Ingest the inbox into the configured store; ``settle_s`` None: the configuration's settle time.
    Raises InboxRefused (a StorageFault) before opening the store if the data folder is inside the inbox."""
    settings = Settings.load(data_dir=data, db=db)
    refuse_store_inside(inbox, [settings.data_dir])        # before the migrations create a database there
    # A full disk or a read-only store stops the run with StorageFault, its uncommitted samples removed.
    with _storage_guard(data, db, "the files not stored wait in the inbox for the next run") as cleanups:
        settings, engine, sessions, series = open_store(data, db)
        cleanups.append(engine.dispose)
        cleanups.append(lambda: remove_uncommitted_samples(inbox, sessions, series.root))
        dest = Destinations(settings.archive_dir, settings.quarantine_dir)
        with _bar(progress) as bar:
            task = bar.add_task("ingest", total=None)
            summary = ingest_inbox(inbox, sessions, series, dest, on_file=lambda path, outcome: bar.advance(task),
                                   on_scan=lambda n: bar.update(task, total=n),
                                   keymap=KeyMap(settings.characteristics), workers=workers,
                                   settle_s=settings.settle_s if settle_s is None else settle_s,
                                   copy_links=settings.symlinks == "copy")
    engine.dispose()
    return summary


def run_nightly(inbox: Path, data: Path | None, db: str | None,
                progress: Callable[[], Progress] | None = None, dask: str | None = None,
                on_summary: Callable[[object], None] = lambda summary: None, model: str | None = None,
                settle_s: float | None = None, diagnose: bool = True) -> int:
    """Ingest (files unmodified for ``settle_s`` seconds, default the configuration's), compute
    (``model``: default :data:`NIGHTLY_MODEL`, both models; "analytical" skips the multibody one),
    quality, diagnose (``diagnose=False`` leaves it for a later night or ``rackqc diagnose``), each
    stage's summary handed to ``on_summary`` when it ends; compute and diagnose run on the Dask
    cluster ``dask`` if given. Exit 3 if any file was quarantined, else 4 if any prediction failed."""
    summary = run_ingest(inbox, data, db, progress, settle_s=settle_s)
    on_summary(summary)
    computed = run_compute(data, db, model or NIGHTLY_MODEL, progress=progress, dask=dask)
    on_summary(computed)
    on_summary(run_quality(data, db, progress=progress))
    if diagnose:
        on_summary(run_diagnose_stage(data, db, progress=progress, dask=dask))
    return summary.exit_code or computed.exit_code


#: What the nightly job predicts with: every model that can be imported (the analytical and the
#: multibody one), incremental; ``rackqc nightly --model analytical`` skips the multibody one
#: (docs/performance.md, "The nightly job").
NIGHTLY_MODEL = "all"


def run_compute(data: Path | None, db: str | None, model: str = "analytical", serials: list[str] | None = None,
                workers: int | None = None, progress: Callable[[], Progress] | None = None,
                effects: list[str] | None = None, dask: str | None = None):
    """Predict every bench run whose inputs changed; ``model`` is a registry name or "all";
    ``workers`` None: a process per core for a large batch (rackqc.pipeline.compute.run.compute);
    ``dask``: a Dask scheduler's address or "local" to compute on (raises ClusterUnavailable);
    ``effects``: instead of the baseline, the version ``<model>+<effect>...`` with them fitted per run
    (rackqc.pipeline.compute.effects; raises UnknownEffect)."""
    from rackqc.pipeline.compute import compute, versions_for

    specs, left_out = versions_for(model)
    if effects:
        # Imported only here: it imports the diagnosis library (2-3 s), which the nightly baseline never needs.
        from rackqc.pipeline.compute.effects import effects_version

        specs = [effects_version(spec, effects) for spec in specs]
    # A gear set's predictions commit together: a storage fault leaves the earlier gear sets whole,
    # and the prediction files of the one it stopped are removed.
    with _storage_guard(data, db, "the next run predicts the gear sets left") as cleanups:
        _, engine, _, series = open_store(data, db)
        cleanups.append(lambda: remove_unreferenced_predictions(engine, series.root))
        try:
            with _bar(progress) as bar:
                task = bar.add_task("compute", total=None)
                summary = compute(engine, series, specs, serials, workers,
                                  on_plan=lambda n: bar.update(task, total=n),
                                  on_gear_set=lambda serial: bar.advance(task), dask=dask)
        finally:
            engine.dispose()
    summary.unavailable = left_out
    return summary


def run_quality(data: Path | None, db: str | None, serials: list[str] | None = None,
                progress: Callable[[], Progress] | None = None):
    """Store the ISO class of every CMM report and the flags of every gear set whose inputs changed
    (rackqc.pipeline.quality.run); runs after compute, which it does not need: predicted flags come
    from the CMM alone."""
    from rackqc.pipeline.quality.run import run_quality as judge

    with _storage_guard(data, db, "the next run judges what is left"):
        _, engine, _, series = open_store(data, db)
        try:
            with _bar(progress) as bar:
                task = bar.add_task("quality", total=None)
                summary = judge(engine, series, serials, on_plan=lambda n: bar.update(task, total=n),
                                on_chunk=lambda n: bar.advance(task, n))
        finally:
            engine.dispose()
    return summary


def run_diagnose_stage(data: Path | None, db: str | None, serials: list[str] | None = None,
                       workers: int | None = None, progress: Callable[[], Progress] | None = None,
                       dask: str | None = None):
    """Diagnose every gear set whose stored baselines changed and store the reports
    (rackqc.pipeline.diagnose.run), in ``workers`` processes or on the Dask cluster ``dask``;
    runs after compute, whose stored predictions it reads.
    Each gear set's diagnoses commit together: a storage fault leaves the earlier ones whole."""
    # Imported only here: the diagnosis library costs 2-3 s to import, which ingest alone never needs.
    from rackqc.pipeline.diagnose.run import diagnose_stage

    with _storage_guard(data, db, "the next run diagnoses the gear sets left"):
        settings, engine, _, series = open_store(data, db)
        try:
            with _bar(progress) as bar:
                task = bar.add_task("diagnose", total=None)
                summary = diagnose_stage(engine, series, serials, workers,
                                         on_plan=lambda n: bar.update(task, total=n),
                                         on_gear_set=lambda serial: bar.advance(task),
                                         cmm_uncertainty=settings.cmm_uncertainty_table, dask=dask)
        finally:
            engine.dispose()
    return summary


def _storage_guard(data: Path | None, db: str | None, then: str):
    """Storage faults in the block become StorageFault naming this store and ``then``, what the
    next run does about the work left (rackqc.pipeline.faults)."""
    settings = Settings.load(data_dir=data, db=db)
    return storage_faults(describe(settings.db_url, settings.data_dir), settings.data_dir, then)


def _bar(progress: Callable[[], Progress] | None) -> Progress:
    """The caller's progress bar, or a disabled one that draws nothing (tests, library use)."""
    return progress() if progress else Progress(disable=True)
