"""The options every command shares, and its progress bar."""

from __future__ import annotations

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from rackqc.cli.console import err

DataOpt = typer.Option(None, "--data", envvar="RACKQC_DATA", help="Data folder (SQLite file, Parquet, archive).")
DbOpt = typer.Option(None, "--db", envvar="RACKQC_DB", help="SQLAlchemy URL of the store (default: SQLite in --data).")
DaskOpt = typer.Option(None, "--dask", envvar="RACKQC_DASK",
                       help="Run on a Dask cluster: the scheduler's address (tcp://host:8786), or local for a "
                            "LocalCluster of --workers processes; its workers must see the same --data and --db.")


def progress() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=err, transient=False)
