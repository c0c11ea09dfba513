"""Each stage of the nightly job as a function from configuration to a result.

The CLI only parses flags and calls these; tests call them directly.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Callable

from rich.console import Console
from rich.markup import escape
from rich.progress import Progress

from db.engine import make_engine, session_factory, upgrade
from db.series import SeriesStore
from pipeline.config import Settings
from pipeline.ingest.faults import (describe, remove_uncommitted_samples, remove_unreferenced_predictions,
                                    storage_faults)
from pipeline.ingest.keymap import KeyMap
from pipeline.ingest.run import Destinations, IngestSummary, ingest_inbox

console = Console(stderr=True)


def open_store(data: Path | None = None, db: str | None = None):
    """Settings, a migrated engine, a session factory and the series store."""
    settings = Settings.load(data_dir=data, db=db)
    engine = make_engine(settings.db_url)
    upgrade(engine)
    return settings, engine, session_factory(engine), SeriesStore(settings.series_root)


def run_ingest(inbox: Path, data: Path | None, db: str | None,
               progress: Callable[[], Progress] | None = None, workers: int | None = None) -> IngestSummary:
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
                                   keymap=KeyMap(settings.characteristics), workers=workers)
    engine.dispose()
    for path, message in summary.errors:
        console.print(f"[red]quarantined[/red] {message}", soft_wrap=True)
    for path in summary.waiting:
        console.print(f"[yellow]waiting[/yellow] {path}: companion file whose report has not arrived", soft_wrap=True)
    counts = ", ".join(f"{n} {what}" for what, n in sorted(summary.counts.items())) or "no files"
    console.print(f"ingest: {counts}")
    return summary


def run_nightly(inbox: Path, data: Path | None, db: str | None,
                progress: Callable[[], Progress] | None = None, dask: str | None = None) -> int:
    """Ingest, then the later stages (compute on the Dask cluster ``dask`` if given); exit 3 if any
    file was quarantined, else 4 if any prediction failed."""
    summary = run_ingest(inbox, data, db, progress)
    computed = run_compute(data, db, NIGHTLY_MODEL, progress=progress, dask=dask)
    run_quality(data, db, progress=progress)
    return summary.exit_code or computed.exit_code


#: What the nightly job predicts with: the analytical model alone, incremental, in a few seconds
#: for a day's gear sets; the multibody model (0.5 s CPU a run) is run on demand (docs/models.md).
NIGHTLY_MODEL = "analytical"


def run_compute(data: Path | None, db: str | None, model: str = NIGHTLY_MODEL, serials: list[str] | None = None,
                workers: int | None = None, progress: Callable[[], Progress] | None = None,
                effects: list[str] | None = None, dask: str | None = None):
    """Predict every bench run whose inputs changed; ``model`` is a registry name or "all";
    ``workers`` None: a process per core for a large batch (pipeline.compute.run.compute);
    ``dask``: a Dask scheduler's address or "local" to compute on (raises ClusterUnavailable);
    ``effects``: instead of the baseline, the version ``<model>+<effect>...`` with them fitted per run
    (pipeline.compute.effects; raises UnknownEffect)."""
    from pipeline.compute import compute, versions_for

    specs, left_out = versions_for(model)
    if effects:
        # Imported only here: it imports the diagnosis library (2-3 s), which the nightly baseline never needs.
        from pipeline.compute.effects import effects_version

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
    for reason in left_out.values():
        console.print(f"[yellow]skipped[/yellow] {reason}", soft_wrap=True)
    for serial in summary.unknown_serials:
        console.print(f"[yellow]unknown[/yellow] gear set {serial}: no bench run in the store", soft_wrap=True)
    for message in summary.errors:
        console.print(f"[red]error[/red] {message}", soft_wrap=True)
    for message in summary.pending:
        console.print(f"[yellow]pending[/yellow] {message}", soft_wrap=True)
    done = ", ".join(f"{n} {name}" for name, n in sorted(summary.computed.items())) or "0"
    console.print(f"compute: {summary.gear_sets} gear sets, runs predicted {done}, {len(summary.errors)} errors, "
                  f"{summary.unchanged} unchanged, {len(summary.pending)} pending (no CMM report before the run)")
    return summary


def run_quality(data: Path | None, db: str | None, serials: list[str] | None = None,
                progress: Callable[[], Progress] | None = None):
    """Store the ISO class of every CMM report and the flags of every gear set whose inputs changed
    (pipeline.quality.store); runs after compute, which it does not need: predicted flags come
    from the CMM alone."""
    from pipeline.quality.store import run_quality as judge

    with _storage_guard(data, db, "the next run judges what is left"):
        _, engine, _, series = open_store(data, db)
        try:
            with _bar(progress) as bar:
                task = bar.add_task("quality", total=None)
                summary = judge(engine, series, serials, on_plan=lambda n: bar.update(task, total=n),
                                on_chunk=lambda n: bar.advance(task, n))
        finally:
            engine.dispose()
    for message in summary.pending:
        console.print(f"[yellow]pending[/yellow] {message}", soft_wrap=True)
    console.print(f"quality: {summary.reports} CMM reports graded, {summary.gear_sets} gear sets judged, "
                  f"{summary.unchanged} unchanged, {len(summary.pending)} pending (no product file)")
    return summary


def _storage_guard(data: Path | None, db: str | None, then: str):
    """Storage faults in the block become StorageFault naming this store and ``then``, what the
    next run does about the work left (pipeline.ingest.faults)."""
    settings = Settings.load(data_dir=data, db=db)
    return storage_faults(describe(settings.db_url, settings.data_dir), settings.data_dir, then)


def run_demo(data: Path, serve: bool = True, port: int = 8050,
             progress: Callable[[], Progress] | None = None) -> int:
    """Copy the committed demo plant's inbox into ``data`` and run the nightly job on it."""
    from sample_data import DEMO_PLANT
    from sample_data.plant import restore_report_times

    inbox = Path(data) / "demo-inbox"
    if inbox.exists():
        shutil.rmtree(inbox)
    shutil.copytree(DEMO_PLANT / "inbox", inbox)
    restore_report_times(inbox, json.loads((DEMO_PLANT / "truth.json").read_text(encoding="utf-8")))
    code = run_nightly(inbox, data, None, progress)
    if serve:
        from dashboard.app import serve as serve_dashboard

        serve_dashboard(data=data, host="127.0.0.1", port=port)
    return code


# --- effects list, diagnose, models (pipeline.explain) -------------------------------------

def run_effects_list(plugins: list[Path] | None = None) -> list[dict]:
    """``rackqc effects list``: a table of every registered effect on stdout (broken plug-ins warn)."""
    from rich.table import Table

    from pipeline.explain import effect_rows

    rows = effect_rows(plugins)
    table = Table(title="Effects", show_lines=True)
    for column in ("name", "source", "channels", "parameters [unit] bounds", "physics"):
        table.add_column(column, overflow="fold")
    for e in rows:
        table.add_row(*(escape(v) for v in (e["name"], e["source"], ", ".join(e["channels"]), e["parameters_text"],
                                             e["physics"])))
    Console().print(table)
    return rows


def run_diagnose(serial: str, data: Path | None, db: str | None, model: str = "analytical", as_json: bool = False,
                 plugins: list[Path] | None = None) -> dict:
    """``rackqc diagnose --serial``: the diagnosis of the gear set's latest rack-drive run;
    --json prints exactly :func:`pipeline.explain.contract` on stdout. Raises NotInStore."""
    import json

    from pipeline.explain import contract, diagnose_serial, open_read_only

    store = open_read_only(data, db)
    try:
        result = diagnose_serial(store, serial, model, plugins)
    finally:
        store.engine.dispose()
    out = contract(result.report)
    console.print(f"baseline: {model} prediction {'stored by the compute stage' if result.baseline_source == 'stored' else 'computed now (none stored)'}")
    if as_json:
        print(json.dumps(out, ensure_ascii=False, indent=2))
    else:
        _print_diagnosis(result.report)
    return out


def _print_diagnosis(report: dict) -> None:
    from rich.table import Table

    out = Console()
    out.print(f"[bold]{report['gear_set']}[/bold] ({report['test']}, model {report['model']}): "
              f"missing {', '.join(report['missing']) or 'nothing'}")
    channels = Table(title="Channels")
    for column in ("channel", "rms residual", "noise floor", "unit", "structured"):
        channels.add_column(column)
    for name, c in report["channels"].items():
        channels.add_row(name, _g(c["rms_residual"]), _g(c["noise_floor"]), c["unit"], "yes" if c["structured"] else "no")
    out.print(channels)
    candidates = Table(title="Candidates")
    for column in ("effect", "channel", "explained", "ΔBIC", "plausible", "parameters"):
        candidates.add_column(column, overflow="fold")
    for c in report["candidates"]:
        units = c.get("units", {})
        params = ", ".join(f"{k}={_g(v)} {units.get(k, '')}".strip() for k, v in c["params"].items())
        candidates.add_row(c["effect"] + (" [bold](missing)[/bold]" if c["effect"] in report["missing"] else ""),
                           c["channel"], f"{100 * (c['explained_fraction'] or 0):.1f} %", _g(c["criterion"]),
                           "yes" if c["plausible"] else "no", escape(params))
    out.print(candidates)
    for u in report["unexplained"]:
        out.print(f"unexplained {u['channel']}: {u['description']} ({100 * (u['fraction_of_residual'] or 0):.0f} % "
                  "of the residual)")


def _g(value) -> str:
    return "–" if value is None else f"{value:.4g}"


def run_diagnose_all(data: Path | None, db: str | None, model: str = "analytical", by: str | None = "station",
                     as_json: bool = False, plugins: list[Path] | None = None,
                     progress: Callable[[], Progress] | None = None, workers: int | None = None,
                     dask: str | None = None) -> dict:
    """``rackqc diagnose --all``: every gear set diagnosed, aggregated with diagnose_population;
    in ``workers`` processes or on the Dask cluster ``dask`` (pipeline.explain.diagnose_all)."""
    import json

    from rich.table import Table

    from pipeline.explain import diagnose_all, open_read_only, population_summary

    store = open_read_only(data, db)
    try:
        with _bar(progress) as bar:
            task = bar.add_task("diagnose", total=None)
            reports, skipped = diagnose_all(store, model, plugins, on_total=lambda n: bar.update(task, total=n),
                                            on_gear_set=lambda serial: bar.advance(task), workers=workers,
                                            dask=dask)
    finally:
        store.engine.dispose()
    for message in skipped:
        console.print(f"[yellow]skipped[/yellow] {message}", soft_wrap=True)
    summary = population_summary(reports, by)
    summary["skipped"] = len(skipped)
    if as_json:
        print(json.dumps(summary, ensure_ascii=False, indent=2))
        return summary
    out = Console()
    out.print(f"diagnosed {len(reports)} gear sets ({len(skipped)} skipped), model {model}, by {summary['by']}")
    for g in summary["groups"]:
        table = Table(title=f"{summary['by']} {g['group']}: {g['n_sets']} gear sets, "
                            f"{g['none_missing']} with nothing missing")
        for column in ("effect", "missing", "share", escape("parameter: median [p05, p95]")):
            table.add_column(column, overflow="fold")
        for e in g["effects"]:
            params = "\n".join(f"{p}: {_g(d['p50'])} [{_g(d['p05'])}, {_g(d['p95'])}]" for p, d in e["params"].items())
            table.add_row(e["effect"], str(e["missing_count"]), f"{100 * e['missing_share']:.0f} %", params)
        out.print(table)
    return summary


def run_models(data: Path | None, db: str | None, as_json: bool = False):
    """``rackqc models``: every model version with its population error per channel."""
    from rich.table import Table

    from pipeline.explain import RMS_COLUMNS, open_read_only, model_errors

    store = open_read_only(data, db)
    try:
        frame = model_errors(store)
    finally:
        store.engine.dispose()
    if as_json:
        print(frame.to_json(orient="records", indent=2))
        return frame
    units = {"yoke": "µm", "roll": "deg", "force": "N", "torque": "N·m"}
    table = Table(title="Model versions: per-run RMS error (measured − predicted, one offset per run), median / mean")
    for column in ("version", "effects", "params", "ok", "error", *(escape(f"{c} [{units[c]}]") for c in RMS_COLUMNS)):
        table.add_column(column, overflow="fold")
    for r in frame.to_dict("records"):
        table.add_row(r["version"], r["effects"] or "–", r["params_source"], str(r["ok"]), str(r["error"]),
                      *(f"{_g(_finite(r[c + '_median']))} / {_g(_finite(r[c + '_mean']))}" for c in RMS_COLUMNS))
    Console().print(table)
    return frame


def _finite(value):
    return value if value == value else None


def _bar(progress: Callable[[], Progress] | None) -> Progress:
    """The caller's progress bar, or a disabled one that draws nothing (tests, library use)."""
    return progress() if progress else Progress(disable=True)
