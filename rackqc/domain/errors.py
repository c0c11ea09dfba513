"""The one error every reader raises for input that breaks the data contract."""

from __future__ import annotations

from pathlib import Path


class ReadError(ValueError):
    """A file breaks the contract of ``docs/formats.md``.

    The message always names the file, where in it (``line 12``,
    ``channel 'Rack roll'``, ``key 'rack.normal_module_mm'``), what was found and
    what was expected, so a plant engineer can fix the file without reading code.
    """

    def __init__(self, path: str | Path, where: str, problem: str, expected: str | None = None):
        self.path = str(path)
        self.where = where
        self.problem = problem
        self.expected = expected
        text = f"{self.path}: {where}: {problem}"
        if expected:
            text += f" (expected {expected})"
        super().__init__(text)
