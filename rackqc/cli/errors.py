"""Everyday mistakes at the command line as one or two plain lines and an exit status, never a traceback.

:func:`run` runs the Typer app outside Click's standalone mode, so that both a
usage error (an unknown option value, a missing argument) and the errors a
command raises come back here; :func:`plain` says what the known ones mean and
what to do. Anything it does not know is a bug and keeps its traceback.

Exit status (README.md, "Exit status"): 0 done, 1 a model or Dask cluster that
cannot be used, 2 a mistake in the command (usage, unknown serial, existing
folder, busy port, bad plug-in file), 3 files quarantined, 4 predictions failed,
5 the store cannot be reached or written.
"""

from __future__ import annotations

import errno
import functools
import warnings
from pathlib import Path

import typer

from rackqc.cli.console import say
from rackqc.cli.options import given

EXIT_USAGE = 2
#: The store cannot be reached or written (the same status as rackqc.pipeline.faults.EXIT_STORAGE).
EXIT_STORE = 5


#: Click's exceptions as Typer raises them (Typer 0.29 carries its own copy of Click).
UsageError = typer.BadParameter.__mro__[1]
ClickException = UsageError.__mro__[1]


class Mistake(ClickException):
    """A mistake the command found itself: ``cause`` and ``fix`` are one line each.

    A Click exception, so that the Typer app alone (Typer's test runner, a program calling it)
    also ends with the message and ``code`` instead of a traceback; :func:`run` prints it plainly.
    """

    def __init__(self, cause: str, fix: str = "", code: int = EXIT_USAGE):
        super().__init__(cause)
        self.cause, self.fix, self.code = cause, fix, code
        self.exit_code = code

    def format_message(self) -> str:
        return "\n".join(filter(None, (self.cause, self.fix)))


def plainly(command):
    """``command`` with its :class:`Mistake` told plainly (cause, fix) and ended with its exit status,
    also when the Typer app is called without :func:`run` (Typer's test runner would box it)."""
    @functools.wraps(command)
    def plain_command(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except Mistake as exc:
            _tell(exc)
            raise typer.Exit(exc.code) from None
    return plain_command


def tell_plainly(app) -> None:
    """Wrap every command of ``app`` and of its sub-apps with :func:`plainly` (once each)."""
    for info in app.registered_commands:
        if info.callback is not None and not hasattr(info.callback, "__wrapped__"):
            info.callback = plainly(info.callback)
    for group in app.registered_groups:
        tell_plainly(group.typer_instance)


def run(app, args: list[str] | None = None, prog_name: str = "rackqc") -> int:
    """Run ``app`` on ``args`` (default: the process's) and return its exit status; known
    mistakes print their cause and fix on stderr, unknown exceptions propagate."""
    try:
        with warnings.catch_warnings():
            warnings.showwarning = show_warning
            code = app(args=args, prog_name=prog_name, standalone_mode=False)
    except Mistake as exc:
        _tell(exc)
        return exc.code
    except UsageError as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":     # ``rackqc`` alone: Typer has printed the help
            return exc.exit_code
        command = exc.ctx.command_path if exc.ctx else prog_name
        _tell(Mistake(exc.format_message().replace("Value error, ", ""), f"see {command} --help"))
        return exc.exit_code
    except ClickException as exc:
        _tell(Mistake(exc.format_message(), code=exc.exit_code))
        return exc.exit_code
    except typer.Abort:
        say("stopped", style="red")
        return 130
    except Exception as exc:
        mistake = plain(exc)
        if mistake is None:
            raise
        _tell(mistake)
        return mistake.code
    return code if isinstance(code, int) else 0


def show_warning(message, category=None, filename=None, lineno=None, file=None, line=None) -> None:
    """A warning as one plain line, without the source line Python adds (a broken plug-in warns so)."""
    say(str(message), "warning:", "yellow")
    if "plug-in" in str(message):
        say("correct the file, or leave it out of --plugins and RACKQC_PLUGINS; the other effects are used",
            "fix:", "bold")


def _tell(mistake: Mistake) -> None:
    say(mistake.cause, "error:", "red")
    if mistake.fix:
        say(mistake.fix, "fix:", "bold")


def plain(exc: BaseException) -> Mistake | None:
    """The :class:`Mistake` a known exception amounts to, else None (a bug: keep its traceback)."""
    from sqlalchemy import exc as sa

    if isinstance(exc, sa.ArgumentError | sa.NoSuchModuleError):
        return Mistake(f"the database URL of the {_store()} is not one SQLAlchemy can use: {exc}",
                       "give --db (or RACKQC_DB) as sqlite:///PATH/rackqc.sqlite or "
                       "postgresql+psycopg://USER@HOST/DB", EXIT_STORE)
    if isinstance(exc, sa.OperationalError) and "no such table" in str(exc) or \
            isinstance(exc, sa.ProgrammingError) and "does not exist" in str(exc):
        return Mistake(f"the {_store()} has no rackqc tables ({_first_line(exc.orig or exc)})",
                       "check --data/--db, or fill it first: rackqc ingest INBOX (or rackqc demo)", EXIT_STORE)
    if isinstance(exc, sa.OperationalError | sa.InterfaceError):
        return Mistake(f"cannot reach the {_store()}: {_first_line(exc.orig or exc)}",
                       "check --data and --db (or RACKQC_DATA, RACKQC_DB), and that the database server runs; "
                       "rackqc ingest INBOX creates a new store", EXIT_STORE)
    if isinstance(exc, OSError) and exc.errno == errno.EADDRINUSE:
        return Mistake(f"the port is taken by another program ({exc.strerror})",
                       "pass another --port, or stop the program that listens on it")
    return None


def require_store(data, db) -> None:
    """A command that only reads must not create an empty SQLite store where a typo of --data
    points: raise a :class:`Mistake` if the configured SQLite file does not exist."""
    from sqlalchemy.engine import make_url

    from rackqc.config import Settings

    settings = Settings.load(data_dir=data, db=db)
    url = make_url(settings.db_url)
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:") \
            and not Path(url.database).is_file():
        raise Mistake(f"no store in {settings.data_dir} (no file {url.database})",
                      "point --data (or RACKQC_DATA) at the folder rackqc ingest wrote, or fill this one: "
                      "rackqc ingest INBOX --data FOLDER (or rackqc demo)", EXIT_STORE)


def port_in_use(host: str, port: int) -> Mistake | None:
    """A :class:`Mistake` if the server could not listen on ``host:port``: another program listens
    there, or the address is not one of this machine. Checked before a server starts, so that
    nothing claims to serve on someone else's port."""
    import socket

    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        with socket.socket(family) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)     # as waitress binds
            probe.bind((host, port))
    except OverflowError:
        return Mistake(f"port {port} is not a TCP port", "pass --port between 1024 and 65535, e.g. --port 8050")
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            return Mistake(f"port {port} on {host} is taken by another program",
                           f"pass another port, e.g. --port {port + 1}, or stop the program that listens on it")
        return Mistake(f"cannot listen on {host}:{port} ({exc.strerror or exc})",
                       "pass --host an address of this machine (127.0.0.1, or 0.0.0.0 for all) and a free --port")
    return None


def _store() -> str:
    """The store the command was pointed at (its --data and --db, environment or rackqc.toml), no password."""
    from rackqc.config import Settings
    from rackqc.pipeline.faults import describe

    try:
        settings = Settings.load(data_dir=given.get("data"), db=given.get("db"))
        return describe(settings.db_url, settings.data_dir)
    except Exception:            # naming the store must never hide the mistake itself
        return str(given.get("db") or given.get("data") or "")


def _first_line(exc) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]
