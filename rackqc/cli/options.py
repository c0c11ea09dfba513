"""The options every command shares, and its progress bar."""

from __future__ import annotations

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from rackqc.cli.console import err

#: The --data and --db this command was given, so that a message about the store can name it
#: (rackqc.cli.errors); filled by the options' callbacks as Click parses them.
given: dict[str, object] = {}


def _remember(name: str):
    def callback(value):
        given[name] = value
        return value
    return callback


DataOpt = typer.Option(None, "--data", envvar="RACKQC_DATA", callback=_remember("data"),
                       help="Data folder (SQLite file, Parquet, archive).")
DbOpt = typer.Option(None, "--db", envvar="RACKQC_DB", callback=_remember("db"),
                     help="SQLAlchemy URL of the store (default: SQLite in --data).")
DaskOpt = typer.Option(None, "--dask", envvar="RACKQC_DASK",
                       help="Run on a Dask cluster: the scheduler's address (tcp://host:8786), or local for a "
                            "LocalCluster of --workers processes; its workers must see the same --data and --db.")


def progress() -> Progress:
    """A stage's bar: done of total, time so far and, from the rate so far, the time left (a
    multibody compute of a day's runs takes minutes)."""
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(), console=err, transient=False)

SettleOpt = typer.Option(None, "--settle", min=0.0, envvar="RACKQC_SETTLE_S",
                         help="Seconds a file must stay unmodified before it is ingested (default: settle_s of "
                              "rackqc.toml, 5 s); 0 ingests at once.")
