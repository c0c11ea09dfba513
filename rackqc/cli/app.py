"""The ``rackqc`` command: one sub-command per pipeline stage, plus those other packages register.

A package adds commands through the ``rackqc.commands`` entry-point group: each entry
is a function that takes this Typer app and adds its commands to it (the dashboard
adds ``serve`` and ``demo`` this way, so that nothing below the dashboard imports it).
A broken entry warns and the other commands still work.
"""

from __future__ import annotations

from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from rackqc.cli.console import print_summary, say
from rackqc.cli.options import DaskOpt, DataOpt, DbOpt, progress

app = typer.Typer(help="Predict, check and understand the quality of rack-and-pinion steering gears.",
                  no_args_is_help=True, add_completion=False)
#: The entry-point group through which packages add commands (see the module's docstring).
COMMANDS_GROUP = "rackqc.commands"

@app.command()
def ingest(inbox: Path = typer.Argument(..., exists=True, file_okay=False, help="Folder the plant delivers to."),
           data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt) -> None:
    """Ingest every file in INBOX; exit 0 if all went in, 3 if some were quarantined."""
    from rackqc.pipeline.stages import run_ingest

    with _storage_errors():
        summary = run_ingest(inbox, data, db, progress)
    print_summary(summary)
    raise typer.Exit(summary.exit_code)


class ModelChoice(str, Enum):
    """The models of rackqc.pipeline.compute.models.REGISTRY, and all of them."""

    analytical = "analytical"
    multibody = "multibody"
    all = "all"


@app.command()
def nightly(inbox: Path = typer.Argument(..., exists=True, file_okay=False),
            data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt, dask: Optional[str] = DaskOpt,
            model: Optional[ModelChoice] = typer.Option(None, "--model",
                                                        help="Model to predict with (default: all, both models; "
                                                             "analytical skips the multibody one).")) -> None:
    """The nightly job: ingest the inbox, then compute, quality and diagnosis on what changed."""
    from rackqc.pipeline.stages import run_nightly

    with _cluster_errors(), _storage_errors():
        raise typer.Exit(run_nightly(inbox, data, db, progress, dask, on_summary=print_summary,
                                     model=model.value if model else None))


@app.command()
def compute(model: ModelChoice = typer.Option("analytical", "--model",
                                              help="Model to predict with; all: every model that can be imported."),
            serial: Optional[list[str]] = typer.Option(None, "--serial", help="Only this gear set (repeatable)."),
            data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt,
            workers: Optional[int] = typer.Option(None, "--workers", min=1,
                                                  help="Worker processes (default: one per core from 100 gear sets)."),
            effects: str = typer.Option("", "--effects",
                                        help="Comma-separated effects fitted per run on top of the model, as version "
                                             "<model>+<effect>...; its model error is out of sample."),
            dask: Optional[str] = DaskOpt) -> None:
    """Predict every bench run whose inputs changed; exit 0 if all went well, 4 if some predictions
    failed (error rows), 1 if the model asked for cannot be imported."""
    from rackqc.pipeline.compute.effects import UnknownEffect
    from rackqc.pipeline.compute.models import ModelUnavailable
    from rackqc.pipeline.stages import run_compute

    names = [e.strip() for e in effects.split(",") if e.strip()]
    try:
        with _cluster_errors(), _storage_errors():
            summary = run_compute(data, db, model.value, serial or None, workers, progress, names or None, dask)
    except (ModelUnavailable, UnknownEffect) as exc:
        say(str(exc), style="red")
        raise typer.Exit(1)
    print_summary(summary)
    raise typer.Exit(summary.exit_code)


@app.command()
def quality(serial: Optional[list[str]] = typer.Option(None, "--serial", help="Only this gear set (repeatable)."),
            data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt) -> None:
    """Store the ISO 1328-1 class of every CMM report and the flags of every gear set whose inputs
    changed (nightly runs it after compute; docs/quality.md)."""
    from rackqc.pipeline.stages import run_quality

    with _storage_errors():
        print_summary(run_quality(data, db, serial or None, progress))


@app.command()
def export(serial: str = typer.Argument(..., help="Gear set serial."),
           out: Path = typer.Option(..., "--out", file_okay=False, help="Folder to write the files into."),
           data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt) -> None:
    """Write SERIAL's measured and predicted channels, CSV and Parquet per bench run; exit 2 for an unknown serial."""
    from rackqc.read.export import UnknownGearSet, run_export

    try:
        paths = run_export(serial, out, data, db)
    except UnknownGearSet as exc:
        say(str(exc), style="red")
        raise typer.Exit(2)
    say(f"wrote {len(paths)} files to {out}")


@app.command("sample-data")
def sample_data(out: Path = typer.Argument(..., help="Folder to write OUT/inbox and OUT/truth.json into."),
                sets: int = typer.Option(40, "--sets", min=1, help="Number of gear sets."),
                seed: int = typer.Option(1, "--seed"),
                hidden: str = typer.Option("", "--hidden", help="Hidden effects, comma-separated.")) -> None:
    """Write a synthetic plant in the plant's real formats, with optional hidden effects."""
    from rackqc.sample_data.plant import generate_plant

    names = [h.strip() for h in hidden.split(",") if h.strip()]
    generate_plant(out, n_sets=sets, seed=seed, hidden=names)
    say(f"wrote {sets} gear sets to {out / 'inbox'} (truth in {out / 'truth.json'})")


effects_app = typer.Typer(help="The effects diagnosis can fit: built-ins and plug-ins.", no_args_is_help=True)
app.add_typer(effects_app, name="effects")
PluginsOpt = typer.Option(None, "--plugins", help="Plug-in file or folder (repeatable; also $RACKQC_PLUGINS).")


@effects_app.command("list")
def effects_list(plugins: Optional[list[Path]] = PluginsOpt) -> None:
    """Every effect: name, source, channels, parameters with units and bounds, physics; a broken plug-in warns."""
    import warnings

    from rackqc.cli.reports import run_effects_list

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_effects_list(plugins)
    for w in caught:
        say(str(w.message), "warning", "yellow")


class BaselineChoice(str, Enum):
    analytical = "analytical"
    multibody = "multibody"


@app.command("diagnose")
def diagnose_cmd(serial: Optional[str] = typer.Option(None, "--serial", help="Gear set to diagnose."),
                 all_sets: bool = typer.Option(False, "--all", help="Every gear set, aggregated."),
                 model: BaselineChoice = typer.Option("analytical", "--model", help="Baseline model version."),
                 as_json: bool = typer.Option(False, "--json", help="JSON on stdout (docs/diagnosis.md)."),
                 by: str = typer.Option("station", "--by", help="--all: group by station, day, batch or none."),
                 plugins: Optional[list[Path]] = PluginsOpt,
                 data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt,
                 workers: Optional[int] = typer.Option(None, "--workers", min=1,
                                                       help="--all: worker processes (default: one per core "
                                                            "from 40 gear sets)."),
                 dask: Optional[str] = DaskOpt) -> None:
    """Which known effect the baseline misses on a gear set's rack-drive run (--serial), or how often over
    every gear set (--all); exit 2 for an unknown serial or neither option."""
    from rackqc.cli.reports import run_diagnose, run_diagnose_all
    from rackqc.read.gearset import NotInStore

    if all_sets == bool(serial):
        say("give either --serial S or --all", style="red")
        raise typer.Exit(2)
    if all_sets:
        with _cluster_errors():
            run_diagnose_all(data, db, model.value, None if by == "none" else by, as_json, plugins, progress,
                             workers, dask)
        return
    try:
        run_diagnose(serial, data, db, model.value, as_json, plugins)
    except NotInStore as exc:
        say(str(exc), style="red")
        raise typer.Exit(2)


@app.command("models")
def models_cmd(as_json: bool = typer.Option(False, "--json", help="JSON records on stdout."),
               data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt) -> None:
    """Every model version with its population error: median and mean per-run RMS per channel, ok/error rows."""
    from rackqc.cli.reports import run_models

    run_models(data, db, as_json)


def _cluster_errors():
    """A Dask cluster that cannot be reached ends the command with its message and exit 1."""
    from rackqc.pipeline.parallel import ClusterUnavailable

    return _ending(ClusterUnavailable, 1)


def _storage_errors():
    """A full disk or a read-only store ends the command with its message and exit 5 (rackqc.pipeline.faults)."""
    from rackqc.pipeline.faults import EXIT_STORAGE, StorageFault

    return _ending(StorageFault, EXIT_STORAGE)


@contextmanager
def _ending(errors: type[Exception], code: int):
    """``errors`` end the command with their message in red and exit status ``code``, no traceback."""
    try:
        yield
    except errors as exc:
        say(str(exc), style="red")
        raise typer.Exit(code)


def add_registered_commands(target: typer.Typer = app) -> list[str]:
    """Add the commands of every ``rackqc.commands`` entry point to ``target``; a broken one warns.
    Returns the entry points' names."""
    import importlib.metadata
    import warnings

    names = []
    for ep in importlib.metadata.entry_points(group=COMMANDS_GROUP):
        try:
            ep.load()(target)
            names.append(ep.name)
        except Exception as exc:   # a broken plug-in must not take the other commands down
            warnings.warn(f"commands {ep.name!r} ({ep.value}) could not be loaded: {exc}", stacklevel=2)
    return names


add_registered_commands()


def main() -> None:
    """The console entry point."""
    app()
