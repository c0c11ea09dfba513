"""The ``rackqc`` command line: it parses flags, calls a stage or the read side, prints the result."""

from rackqc.cli.app import app

__all__ = ["app"]
