"""Characteristic keys: from a plant's characteristic names to contract keys.

A CMM program names its characteristics as the plant likes
(``Flankenlinie links 7``); the pipeline speaks the contract keys of
``docs/formats.md`` (``HELIX_L_07``). The translation is configuration, a
``[characteristics]`` table of ``regex = "template"`` pairs, never code.

Also here, because both CMM readers (DFQ and CALYPSO) need them and they are
about characteristics rather than a file format: the unit factor of a kind,
the error for a file without any rack characteristic, and the construction of
the long CMM table.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

from rackqc.domain.errors import ReadError
from rackqc.domain.limits import first_implausible, implausible
from rackqc.domain.records import CMM_COLUMNS, KIND_UNITS
from rackqc.pipeline.ingest.text import normalize_unit, read_text

#: A contract key: kind, underscore, two-digit tooth-space number.
CONTRACT_KEY = re.compile(r"(?P<kind>" + "|".join(KIND_UNITS) + r")_(?P<jj>\d{2})")


class KeyMap:
    """Maps characteristic names to ``(key, kind, space)``.

    Parameters
    ----------
    patterns
        ``{regex: template}``. A name that fully matches ``regex`` becomes
        ``template.format(**groups)``, where groups made only of digits are
        passed as ``int`` so that ``{jj:02d}`` works. The result must be a
        contract key. Patterns are tried in the given order.

    Contract keys (``POS_01``, ``HELIX_L_07``, ...) always map to themselves
    and are tried before the patterns: a contract key means what the contract
    says in every plant, whatever a pattern would make of it.

    Examples
    --------
    >>> km = KeyMap({r"Flankenlinie links (?P<jj>\\d+)": "HELIX_L_{jj:02d}"})
    >>> km.resolve("Flankenlinie links 7")
    ('HELIX_L_07', 'HELIX_L', 7)
    >>> km.resolve("Diameter") is None
    True
    """

    def __init__(self, patterns: Mapping[str, str] | None = None):
        self.patterns = dict(patterns or {})
        self._rules = [_compile_rule(p, t) for p, t in self.patterns.items()]
        # Files repeat the same names over and over: resolve each name once.
        self._cache: dict[str, tuple[str, str, int] | None] = {}

    @classmethod
    def from_toml(cls, path: str | Path) -> KeyMap:
        """Build from the ``[characteristics]`` table of a TOML file.

        Use literal strings (single quotes) for the regexes, so that ``\\d``
        needs no escaping::

            [characteristics]
            'Flankenlinie links (?P<jj>\\d+)' = "HELIX_L_{jj:02d}"
        """
        text, _ = read_text(path)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            line = re.search(r"line (\d+)", str(exc))
            where = f"line {line.group(1)}" if line else "TOML"
            raise ReadError(path, where, f"not valid TOML: {exc}", "a TOML file") from None
        table = data.get("characteristics")
        if not isinstance(table, dict):
            raise ReadError(
                path, "[characteristics]", "table missing",
                "a [characteristics] table of 'regex' = \"template\" pairs",
            )
        for pattern, template in table.items():
            if not isinstance(template, str):
                raise ReadError(
                    path, f"[characteristics] {pattern!r}",
                    f"template is {type(template).__name__} {template!r}",
                    'a string such as "HELIX_L_{jj:02d}"',
                )
        try:
            return cls(table)
        except ValueError as exc:
            raise ReadError(path, "[characteristics]", str(exc), "valid Python regexes") from None

    def resolve(self, name: str) -> tuple[str, str, int] | None:
        """``(key, kind, space)`` for a characteristic name, or ``None`` if unmapped.

        Raises ``ValueError`` if a pattern matches but its template does not
        give a contract key: that is a configuration error, not an unmapped name.
        """
        try:
            return self._cache[name]
        except KeyError:
            pass
        resolved = self._resolve(name.strip())
        self._cache[name] = resolved
        return resolved

    def _resolve(self, name: str) -> tuple[str, str, int] | None:
        hit = _contract_key(name)
        if hit is not None:
            return hit
        for regex, template in self._rules:
            match = regex.fullmatch(name)
            if match is None:
                continue
            key = _fill(template, match, regex.pattern)
            hit = _contract_key(key)
            if hit is None:
                raise ValueError(
                    f"keymap pattern {regex.pattern!r} maps {name!r} to {key!r}, "
                    "which is not a contract key such as HELIX_L_07"
                )
            return hit
        return None

    def __repr__(self) -> str:
        return f"KeyMap({self.patterns!r})"


def _compile_rule(pattern: str, template: str) -> tuple[re.Pattern[str], str]:
    try:
        return re.compile(pattern), template
    except re.error as exc:
        raise ValueError(f"keymap pattern {pattern!r} is not a valid regex: {exc}") from None


def _fill(template: str, match: re.Match[str], pattern: str) -> str:
    groups = {k: _digits_to_int(v) for k, v in match.groupdict().items() if v is not None}
    positional = [_digits_to_int(v) for v in match.groups()]
    try:
        return template.format(*positional, **groups)
    except (KeyError, IndexError, ValueError) as exc:
        raise ValueError(
            f"keymap template {template!r} of pattern {pattern!r} cannot be filled "
            f"from {match.group(0)!r}: {exc!r}"
        ) from None


def _digits_to_int(text: str | None) -> str | int | None:
    return int(text) if text is not None and text.isascii() and text.isdigit() else text


def _contract_key(name: str) -> tuple[str, str, int] | None:
    match = CONTRACT_KEY.fullmatch(name)
    if match is None:
        return None
    return name, match["kind"], int(match["jj"])


#: The identity mapping alone: files that already use contract keys.
DEFAULT_KEYMAP = KeyMap()


# (file unit, canonical unit) -> factor, for the units the contract allows in
# CMM reports. Explicit, so that mm -> um is exactly 1000 and anything else
# (cm, inch, a length given for an angle) is an error, never a guess.
_CMM_FACTORS = {
    ("mm", "mm"): 1.0,
    ("um", "mm"): 1e-3,
    ("mm", "um"): 1e3,
    ("um", "um"): 1.0,
    ("deg", "deg"): 1.0,
}
_CMM_SPELLINGS = {"mm": "mm", "um": "µm, um", "deg": "deg, °"}


class UnitMismatch(ValueError):
    """A CMM unit that does not fit its characteristic; the reader adds the file and where."""

    def __init__(self, problem: str, expected: str):
        super().__init__(f"{problem} (expected {expected})")
        self.problem, self.expected = problem, expected


def kind_factor(kind: str, unit: str | None) -> float:
    """Factor from a file's ``unit`` to the canonical unit of ``kind`` (``KIND_UNITS``).

    A missing or blank unit means the file uses the canonical unit. Raises
    :class:`UnitMismatch` naming the accepted units if ``unit`` does not fit.
    """
    canonical = KIND_UNITS[kind]
    if unit is None or not unit.strip():
        return 1.0
    factor = _CMM_FACTORS.get((normalize_unit(unit), canonical))
    if factor is None:
        accepted = ", ".join(_CMM_SPELLINGS[u] for u, c in _CMM_FACTORS if c == canonical)
        raise UnitMismatch(f"unit {unit!r} does not fit {kind}", f"one of {accepted}")
    return factor


#: What a keymap pattern must produce, for the error when one does not.
KEYMAP_EXPECTED = "a keymap whose templates give contract keys such as HELIX_L_07"


def no_rack_characteristics(path: str | Path, where: str, names: Sequence[str]) -> ReadError:
    """The error for a CMM file in which no characteristic maps to a rack key."""
    shown = ", ".join(repr(n) for n in names[:3]) + (", ..." if len(names) > 3 else "")
    return ReadError(
        path,
        where,
        f"holds no rack characteristics: none of its {len(names)} characteristic "
        f"names maps to a contract key ({shown or 'no names at all'})",
        "contract keys such as POS_01 or HELIX_L_07, or plant names mapped in the keymap",
    )


def empty_cmm_columns() -> dict[str, list]:
    """One empty list per column of ``CMM_COLUMNS``, to be filled by a reader."""
    return {name: [] for name in CMM_COLUMNS}


_FLOAT_COLUMNS = ("value", "nominal", "lower_limit", "upper_limit")
_INT_COLUMNS = ("space", "attribute", "source_line")
# Optional text: kept as object so that a missing entry is None, as records.py says.
_OPTIONAL_TEXT_COLUMNS = ("batch", "operator", "machine")


def cmm_frame(columns: Mapping[str, list], path: str | Path) -> pd.DataFrame:
    """The long CMM table from its column lists, with the dtypes of ``CMM_COLUMNS``.

    Raises :class:`ReadError` naming the line of a number that is infinite or
    beyond :data:`~rackqc.domain.limits.MAX_MAGNITUDE` (a corrupt file, not a
    measurement); NaN stays, it is the contract's empty field.
    """
    for name in _FLOAT_COLUMNS:
        i = first_implausible(columns[name], allow_nan=True)
        if i is not None:
            unit = columns["unit"][i]
            raise ReadError(path, f"line {columns['source_line'][i]}, {columns['key'][i]}",
                            *implausible(columns[name][i], unit, name))
    data = {}
    for name in CMM_COLUMNS:
        values = columns[name]
        if name == "measured_at":
            # Microseconds: what datetime carries, and pandas' own default for it.
            data[name] = pd.Series(values, dtype="datetime64[us]")
        elif name in _FLOAT_COLUMNS:
            data[name] = pd.Series(values, dtype="float64")
        elif name in _INT_COLUMNS:
            data[name] = pd.Series(values, dtype="int64")
        elif name in _OPTIONAL_TEXT_COLUMNS:
            data[name] = pd.Series(values, dtype=object)
        else:
            data[name] = pd.Series(values, dtype="str")
    return pd.DataFrame(data, columns=CMM_COLUMNS)
