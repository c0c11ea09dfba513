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

from rackqc.cli import tolerance as tolerance_command
from rackqc.cli.console import print_summary, say
from rackqc.cli.errors import Mistake, require_store, tell_plainly
from rackqc.cli.options import DaskOpt, DataOpt, DbOpt, SettleOpt, progress

app = typer.Typer(help="Predict, check and understand the quality of rack-and-pinion steering gears.",
                  no_args_is_help=True, add_completion=False)
#: The entry-point group through which packages add commands (see the module's docstring).
COMMANDS_GROUP = "rackqc.commands"

@app.command()
def ingest(inbox: Path = typer.Argument(..., exists=True, file_okay=False, help="Folder the plant delivers to."),
           data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt, settle: Optional[float] = SettleOpt) -> None:
    """Ingest every file in INBOX; exit 0 if all went in, 3 if some were quarantined."""
    from rackqc.pipeline.stages import run_ingest

    with _storage_errors():
        summary = run_ingest(inbox, data, db, progress, settle_s=settle)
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
            settle: Optional[float] = SettleOpt,
            model: Optional[ModelChoice] = typer.Option(None, "--model",
                                                        help="Model to predict with (default: all, both models; "
                                                             "analytical skips the multibody one)."),
            diagnose: bool = typer.Option(True, "--diagnose/--no-diagnose",
                                          help="Diagnose what changed (default), or leave the diagnosis stage "
                                               "for a later night.")) -> None:
    """The nightly job: ingest the inbox, then compute, quality and diagnosis on what changed."""
    from rackqc.pipeline.stages import run_nightly

    with _cluster_errors(), _storage_errors():
        raise typer.Exit(run_nightly(inbox, data, db, progress, dask, on_summary=print_summary,
                                     model=model.value if model else None, settle_s=settle, diagnose=diagnose))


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

    require_store(data, db)
    try:
        paths = run_export(serial, out, data, db)
    except UnknownGearSet:
        raise unknown_serial(serial) from None
    say(f"wrote {len(paths)} files to {out}")


@app.command("sample-data")
def sample_data(out: Path = typer.Argument(..., help="Folder to write OUT/inbox and OUT/truth.json into."),
                sets: int = typer.Option(40, "--sets", min=1, help="Number of gear sets."),
                seed: int = typer.Option(1, "--seed"),
                hidden: str = typer.Option("", "--hidden", help="Hidden effects, comma-separated "
                                                                "(rackqc effects list names them)."),
                outside: str = typer.Option("", "--outside", help="Hidden effects no catalogue has, comma-separated: "
                                                                  "roll_gain_along_stroke, yoke_gain_in_time, "
                                                                  "within_tooth_ripple, space_dent."),
                model_errors: str = typer.Option("", "--model-errors", help="The bench's model differs from the "
                                                 "analytical one: engagement_shape, gain, position_shift "
                                                 "(comma-separated)."),
                coloured_noise: Optional[list[str]] = typer.Option(
                    None, "--coloured-noise", help="AR(1) sensor noise on the rack drive, CHANNEL:PHI:SIGMA in the "
                                                   "channel's unit, e.g. yoke:0.99:0.2 (µm); repeatable."),
                overwrite: bool = typer.Option(False, "--overwrite",
                                               help="Replace OUT/inbox and OUT/truth.json if they exist.")) -> None:
    """Write a synthetic plant in the plant's real formats, with optional hidden effects, effects outside the
    catalogue, baseline model errors and coloured sensor noise (docs/diagnosis.md, "The harder generator");
    exit 2 for an unknown name, a malformed --coloured-noise or an OUT/inbox that is not empty (without
    --overwrite)."""
    from rackqc.sample_data.hidden import MODEL_ERRORS, OUTSIDE_EFFECTS
    from rackqc.sample_data.plant import generate_plant

    names = known_effects(hidden, "--hidden") + known_names(outside, "--outside", OUTSIDE_EFFECTS)
    errors = known_names(model_errors, "--model-errors", MODEL_ERRORS)
    noise = dict(coloured_spec(text) for text in coloured_noise or [])
    inbox = out / "inbox"
    if not overwrite and inbox.is_dir() and any(inbox.iterdir()):
        raise Mistake(f"{inbox} already holds files", "pass --overwrite to replace them, or another folder")
    generate_plant(out, n_sets=sets, seed=seed, hidden=names, overwrite=overwrite, model_errors=errors,
                   coloured_noise=noise or None)
    say(f"wrote {sets} gear sets to {inbox} (truth in {out / 'truth.json'})")


def unknown_serial(serial: str) -> Mistake:
    return Mistake(f"gear set '{serial}' is not in the store", "rackqc list shows the store's gear sets and racks "
                                                           "(rackqc list --help for filters)")


def known_names(text: str, option: str, known) -> list[str]:
    """The comma-separated names of ``option``, each one of ``known``; else a :class:`Mistake` naming them."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    wrong = [n for n in names if n not in known]
    if wrong:
        raise Mistake(f"{option}: unknown name(s) {', '.join(wrong)}", f"known are {', '.join(sorted(known))}")
    return names


def coloured_spec(text: str) -> tuple[str, tuple[float, float]]:
    """``CHANNEL:PHI:SIGMA`` of --coloured-noise -> (canonical channel, (φ, σ)); a :class:`Mistake` otherwise."""
    from rackqc.domain.channels import SHORT_NAMES

    by_short = {short: name for name, short in SHORT_NAMES.items()}
    parts = text.split(":")
    hint = "write CHANNEL:PHI:SIGMA, e.g. yoke:0.99:0.2 (φ in [0, 1), σ ≥ 0 in the channel's unit)"
    if len(parts) != 3:
        raise Mistake(f"--coloured-noise {text!r} is not CHANNEL:PHI:SIGMA", hint)
    channel = by_short.get(parts[0].strip(), parts[0].strip())
    if channel not in SHORT_NAMES:
        raise Mistake(f"--coloured-noise {text!r}: unknown channel {parts[0]!r}",
                      f"channels are {', '.join(sorted(by_short))}")
    try:
        phi, sigma = float(parts[1]), float(parts[2])
    except ValueError:
        raise Mistake(f"--coloured-noise {text!r}: φ and σ must be numbers", hint) from None
    if not (0.0 <= phi < 1.0 and sigma >= 0.0):
        raise Mistake(f"--coloured-noise {text!r}: φ {phi:g} or σ {sigma:g} out of range", hint)
    return channel, (phi, sigma)


def known_effects(text: str, option: str) -> list[str]:
    """The comma-separated effect names of ``option``; an unknown one is a :class:`Mistake` naming
    the closest registered name."""
    import difflib

    from rackqc.effects.registry import available_effects

    names = [n.strip() for n in text.split(",") if n.strip()]
    registered = sorted(available_effects()) if names else []
    for name in names:
        if name not in registered:
            close = difflib.get_close_matches(name, registered, n=1)
            raise Mistake(f"{option}: no effect named '{name}'" + (f"; did you mean '{close[0]}'?" if close else ""),
                          f"use one of {', '.join(registered)} (rackqc effects list)")
    return names


effects_app = typer.Typer(help="The effects diagnosis can fit: built-ins and plug-ins.", no_args_is_help=True)
app.add_typer(effects_app, name="effects")
PluginsOpt = typer.Option(None, "--plugins", help="Plug-in file or folder (repeatable; also $RACKQC_PLUGINS).")


@effects_app.command("list")
def effects_list(plugins: Optional[list[Path]] = PluginsOpt) -> None:
    """Every effect: name, source, channels, parameters with units and bounds, physics; a broken plug-in warns."""
    import warnings

    from rackqc.cli.errors import show_warning
    from rackqc.cli.reports import run_effects_list

    # Recorded, not only shown: the registry warns once per plug-in and process, and this list must say it.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_effects_list(plugins)
    for w in caught:
        show_warning(w.message)


class BaselineChoice(str, Enum):
    analytical = "analytical"
    multibody = "multibody"


@app.command("diagnose")
def diagnose_cmd(serial: Optional[str] = typer.Option(None, "--serial", help="Gear set to diagnose."),
                 all_sets: bool = typer.Option(False, "--all", help="Every gear set, aggregated."),
                 model: BaselineChoice = typer.Option("analytical", "--model", help="Baseline model version."),
                 as_json: bool = typer.Option(False, "--json", help="JSON on stdout (docs/diagnosis.md)."),
                 compare: Optional[BaselineChoice] = typer.Option(
                     None, "--compare", help="--serial: also predict with this model; its difference from the "
                                             "baseline competes as a model-form term."),
                 recompute: bool = typer.Option(False, "--recompute",
                                                help="--serial: diagnose now even if the night stored a current "
                                                     "diagnosis."),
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
        raise Mistake("give either --serial S or --all", "rackqc list names the gear sets of the store")
    require_store(data, db)
    if all_sets:
        with _cluster_errors():
            run_diagnose_all(data, db, model.value, None if by == "none" else by, as_json, plugins, progress,
                             workers, dask)
        return
    try:
        run_diagnose(serial, data, db, model.value, as_json, plugins, compare.value if compare else None, recompute)
    except NotInStore:
        raise unknown_serial(serial) from None


@app.command("models")
def models_cmd(as_json: bool = typer.Option(False, "--json", help="JSON records on stdout."),
               data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt) -> None:
    """Every model version with its population error: median and mean per-run RMS per channel, ok/error rows."""
    from rackqc.cli.reports import run_models

    require_store(data, db)
    run_models(data, db, as_json)


class ListChoice(str, Enum):
    gear_sets = "gear-sets"
    racks = "racks"
    days = "days"


class VerdictChoice(str, Enum):
    """rackqc.read.queries.VERDICTS."""

    passed = "pass"
    failed = "fail"
    unknown = "unknown"


@app.command("list")
def list_cmd(what: ListChoice = typer.Argument(ListChoice.gear_sets, help="gear-sets, racks or days."),
             day: Optional[str] = typer.Option(None, "--day", help="Bench day YYYY-MM-DD (or FROM..TO)."),
             station: Optional[str] = typer.Option(None, "--station", help="Bench station, e.g. EOL-3."),
             verdict: Optional[VerdictChoice] = typer.Option(None, "--verdict",
                                                             help="gear-sets: measured verdict of the stored flags."),
             serial: str = typer.Option("", "--serial", help="Serial contains this text."),
             limit: int = typer.Option(50, "--limit", min=1, help="At most this many rows."),
             as_json: bool = typer.Option(False, "--json", help="JSON records on stdout."),
             data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt) -> None:
    """The gear sets (newest tested first), racks or bench days in the store, to find a serial to look at;
    exit 2 for a day that is not a date."""
    from rackqc.cli.reports import run_list
    from rackqc.read.queries import Filters

    first, last = _days(day)
    require_store(data, db)
    run_list(what.value, data, db, Filters(serial_contains=serial, day_from=first, day_to=last, station=station),
             verdict.value if verdict else None, limit, as_json)


def _days(text: str | None):
    """``--day`` as (first, last) dates: one day, or FROM..TO with either end left open."""
    from datetime import date

    if not text:
        return None, None
    first, sep, last = text.partition("..")
    try:
        days = [date.fromisoformat(d) if d else None for d in ((first, last) if sep else (first, first))]
    except ValueError:
        raise Mistake(f"--day: '{text}' is not a date", "give YYYY-MM-DD, or FROM..TO (e.g. 2026-11-30..2026-12-02)")
    return days[0], days[1]


def _cluster_errors():
    """A Dask cluster that cannot be reached ends the command with its message and exit 1."""
    from rackqc.pipeline.parallel import ClusterUnavailable

    return _ending(ClusterUnavailable, 1, "check --dask (or RACKQC_DASK): the scheduler's tcp://host:8786, "
                                          "or local; leave it out to run here")


def _storage_errors():
    """A full disk or a read-only store ends the command with its message and exit 5 (rackqc.pipeline.faults)."""
    from rackqc.pipeline.faults import EXIT_STORAGE, StorageFault

    return _ending(StorageFault, EXIT_STORAGE, "free space on the disk, or make the data folder and the database "
                                               "writable for this user, then run the command again")


@contextmanager
def _ending(errors: type[Exception], code: int, fix: str):
    """``errors`` end the command with their message, ``fix`` and exit status ``code``, no traceback."""
    try:
        yield
    except errors as exc:
        raise Mistake(str(exc), fix, code) from exc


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


tolerance_command.register(app)
add_registered_commands()
tell_plainly(app)


def main() -> None:
    """The console entry point: everyday mistakes end in a cause and a fix (rackqc.cli.errors)."""
    from rackqc.cli import process
    from rackqc.cli.errors import run

    process.start()
    process.leave(run(app))
