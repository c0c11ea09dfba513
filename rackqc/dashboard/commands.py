"""The dashboard's commands, ``rackqc serve`` and ``rackqc demo``, added to the command line through
the ``rackqc.commands`` entry point (pyproject.toml), so that the CLI below never imports the UI."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rackqc.cli.console import print_summary, say
from rackqc.cli.options import DataOpt, DbOpt, progress


def register(app: typer.Typer) -> None:
    """Add ``serve`` and ``demo`` to ``app``."""
    app.command()(serve)
    app.command()(demo)


def serve(host: str = typer.Option("127.0.0.1", "--host",
                                   help="Address to listen on; any but loopback needs --auth-file or --proxy-header."),
          port: int = typer.Option(8050, "--port"), data: Optional[Path] = DataOpt, db: Optional[str] = DbOpt,
          auth_file: Optional[Path] = typer.Option(None, "--auth-file", exists=True, dir_okay=False,
                                                   help="Basic-auth users, 'name:hash' lines "
                                                        "(add one: python -m rackqc.dashboard.auth FILE NAME)."),
          proxy_header: Optional[str] = typer.Option(None, "--proxy-header",
                                                     help="Trust this header of a sign-in proxy, "
                                                          "e.g. X-Forwarded-User.")) -> None:
    """The dashboard over the store, read-only (docs/dashboard.md); exit 2 if it refuses to start."""
    from rackqc.dashboard.app import serve as serve_dashboard
    from rackqc.dashboard.auth import AuthRequired, auth_from

    _port_free(host, port)
    try:
        serve_dashboard(data=data, host=host, port=port, db=db, auth=auth_from(auth_file, proxy_header))
    except (AuthRequired, ValueError) as exc:
        say(str(exc), style="red")
        raise typer.Exit(2)


def demo(data: Optional[Path] = typer.Option(Path("rackqc-data"), "--data", help="Data folder of the demo store."),
         serve: bool = typer.Option(True, help="Open the dashboard afterwards."),
         port: int = typer.Option(8050, "--port")) -> None:
    """The committed sample plant, end to end: ingest, models, then the dashboard on 127.0.0.1."""
    from rackqc.cli.demo import run_demo

    if serve:                 # before the night, not after a minute of it
        _port_free("127.0.0.1", port)
    code = run_demo(data, progress=progress, on_summary=print_summary)
    if serve:
        from rackqc.dashboard.app import serve as serve_dashboard

        serve_dashboard(data=data, host="127.0.0.1", port=port)
    raise typer.Exit(code)


def _port_free(host: str, port: int) -> None:
    """Stop with a cause and a fix (exit 2) if another program listens on the port: the dashboard
    must not announce an address that someone else's server answers."""
    from rackqc.cli.errors import port_in_use

    mistake = port_in_use(host, port)
    if mistake:
        raise mistake
