"""Every effect rackqc knows: the built-ins, installed packages and plug-in files.

Like xarray's backends, effects come from three places, merged in this order
(an earlier one wins a name):

1. the built-ins of :mod:`rackqc.effects.builtin`;
2. the entry-point group ``rackqc.effects`` of installed distributions (an
   entry point names an Effect subclass, or a module whose Effect subclasses
   are all taken);
3. plug-in files: ``*.py`` files, or folders of them, given as ``plugins`` or
   in the environment variable ``RACKQC_PLUGINS`` (``os.pathsep``-separated).
   Each file is imported as a module of its own and every public Effect
   subclass *defined* in it is registered (classes whose name starts with
   ``_`` are helpers and are skipped).

A user adds an effect by writing one such file. A plug-in that fails to import
or whose class breaks the Effect contract (:func:`contract_problems`) is left
out with a ``RuntimeWarning`` naming the file and the reason; a plug-in never
replaces a built-in (or an earlier plug-in) of the same name.

The one mutable global of the package is the cache of loaded plug-ins (keyed
on the resolved plug-in files and their modification times, so editing a file
reloads it); :func:`clear_cache` empties it, e.g. after installing a package
with new entry points.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import inspect
import math
import os
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Iterable, Sequence

from rackqc.domain.channels import PREDICTED
from rackqc.effects.base import Effect, Parameter
from rackqc.effects.builtin import BUILTIN_EFFECTS

ENTRY_POINT_GROUP = "rackqc.effects"
PLUGINS_ENV = "RACKQC_PLUGINS"
BUILTIN = "builtin"


@dataclass(frozen=True)
class EffectSource:
    """Where a registered effect comes from: ``builtin``, ``entry point <spec>`` or a file path."""

    cls: type[Effect]
    source: str


def available_effects(plugins: Sequence[str | os.PathLike] | None = None) -> dict[str, type[Effect]]:
    """Effect name -> Effect class: built-ins, entry points, then plug-in files.

    ``plugins``: plug-in files or folders, used together with those of
    ``$RACKQC_PLUGINS``. Returns a new dict each call (the cache stays intact).
    """
    return {name: entry.cls for name, entry in registered_effects(plugins).items()}


def registered_effects(plugins: Sequence[str | os.PathLike] | None = None) -> dict[str, EffectSource]:
    """Like :func:`available_effects`, with where each effect comes from."""
    return dict(_load(_plugin_key(plugins)))


def describe_effects(plugins: Sequence[str | os.PathLike] | None = None) -> list[dict]:
    """One row per effect, for ``rackqc effects list``.

    Keys: ``name``, ``source`` (builtin / entry point / file path),
    ``channels``, ``parameters`` (name, unit, lower, upper, guess, amplitude,
    doc) and ``physics`` (one line).
    """
    rows = []
    for name, entry in sorted(registered_effects(plugins).items()):
        cls = entry.cls
        rows.append({
            "name": name, "source": entry.source, "channels": list(cls.channels),
            "parameters": [{"name": p.name, "unit": p.unit, "lower": p.lower, "upper": p.upper,
                            "guess": p.guess, "amplitude": p.amplitude, "doc": p.doc} for p in cls.parameters],
            "physics": cls.physics,
        })
    return rows


def clear_cache() -> None:
    """Forget loaded plug-ins and entry points (the next call loads them again)."""
    _load.cache_clear()


def contract_problems(cls: type) -> list[str]:
    """What is wrong with ``cls`` as an Effect class (empty list: it keeps the contract).

    Checked without running it: a name (identifier), a one-line physics text,
    channels among the canonical ones, parameters with a unit, finite bounds
    lower < upper and the guess inside them, unique parameter names, and a
    ``contribution`` of its own.
    """
    if not (inspect.isclass(cls) and issubclass(cls, Effect)):
        return ["is not a subclass of rackqc.effects.base.Effect"]
    problems = []
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        problems.append(f"has no name (class attribute 'name' must be an identifier, found {name!r})")
    physics = getattr(cls, "physics", None)
    if not isinstance(physics, str) or not physics.strip() or "\n" in physics:
        problems.append("has no physics line (class attribute 'physics': one line of text)")
    channels = getattr(cls, "channels", None)
    if not isinstance(channels, tuple) or not channels:
        problems.append("has no channels (class attribute 'channels': a tuple of channel names)")
    else:
        wrong = [c for c in channels if c not in PREDICTED]
        if wrong:
            problems.append(f"channels {wrong} are not canonical (use {sorted(PREDICTED)})")
    parameters = getattr(cls, "parameters", None)
    if not isinstance(parameters, tuple) or not all(isinstance(p, Parameter) for p in parameters):
        problems.append("parameters must be a tuple of rackqc.effects.base.Parameter")
    else:
        problems += _parameter_problems(parameters)
    if cls.contribution is Effect.contribution:
        problems.append("does not implement contribution(ctx, params)")
    return problems


def _parameter_problems(parameters: tuple[Parameter, ...]) -> list[str]:
    problems = []
    names = [p.name for p in parameters]
    if len(set(names)) != len(names):
        problems.append(f"parameter names repeat: {names}")
    for p in parameters:
        bounds = (p.lower, p.upper, p.guess)
        if not p.unit:
            problems.append(f"parameter '{p.name}' has no unit")
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in bounds):
            problems.append(f"parameter '{p.name}' needs finite bounds and guess, found "
                            f"lower={p.lower!r}, upper={p.upper!r}, guess={p.guess!r}")
        elif not p.lower < p.upper:
            problems.append(f"parameter '{p.name}' has bounds [{p.lower}, {p.upper}]: lower must be below upper")
        elif not p.lower <= p.guess <= p.upper:
            problems.append(f"parameter '{p.name}' has its guess {p.guess} outside its bounds "
                            f"[{p.lower}, {p.upper}]")
    return problems


# --- loading -------------------------------------------------------------------------------

def _plugin_key(plugins: Sequence[str | os.PathLike] | None) -> tuple[tuple[str, float], ...]:
    """The plug-in files to load, resolved, each with its mtime: the cache key."""
    given = [Path(p) for p in (plugins or ())]
    given += [Path(p) for p in os.environ.get(PLUGINS_ENV, "").split(os.pathsep) if p.strip()]
    files: dict[str, float] = {}
    for path in given:
        path = path.expanduser().resolve()
        candidates = sorted(path.glob("*.py")) if path.is_dir() else [path]
        for file in candidates:
            files.setdefault(str(file), file.stat().st_mtime if file.exists() else -1.0)
    return tuple(files.items())


@functools.lru_cache(maxsize=16)
def _load(files: tuple[tuple[str, float], ...]) -> tuple[tuple[str, EffectSource], ...]:
    found: dict[str, EffectSource] = {name: EffectSource(cls, BUILTIN) for name, cls in BUILTIN_EFFECTS.items()}
    for spec, classes in _entry_point_classes():
        _register(found, classes, f"entry point {spec}")
    for file, _mtime in files:
        _register(found, _file_classes(Path(file)), file)
    return tuple(found.items())


def _register(found: dict[str, EffectSource], classes: Iterable[type], source: str) -> None:
    for cls in classes:
        problems = contract_problems(cls)
        if problems:
            _warn(source, f"effect class {cls.__name__} breaks the Effect contract: " + "; ".join(problems))
            continue
        if cls.name in found:
            _warn(source, f"effect '{cls.name}' ({cls.__name__}) is already defined by "
                          f"{found[cls.name].source}; keeping that one")
            continue
        found[cls.name] = EffectSource(cls, source)


def _entry_point_classes() -> list[tuple[str, list[type]]]:
    out = []
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        spec = f"{ep.name} = {ep.value}"
        try:
            obj = ep.load()
        except Exception as exc:  # a broken package must not take the registry down
            _warn(f"entry point {spec}", f"failed to load: {type(exc).__name__}: {exc}")
            continue
        out.append((spec, _effect_classes(obj) if isinstance(obj, ModuleType) else [obj]))
    return out


def _file_classes(path: Path) -> list[type]:
    if not path.is_file() or path.suffix != ".py":
        _warn(str(path), "is not a Python file (plug-ins are *.py files or folders of them)")
        return []
    # One module name per file path, so two plug-ins called effects.py do not collide.
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    module_name = f"rackqc_plugin_{path.stem}_{digest}"
    try:
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module      # dataclasses and pickling look the module up
        spec.loader.exec_module(module)
    except Exception as exc:  # any error in user code is a warning, never a crash
        sys.modules.pop(module_name, None)
        _warn(str(path), f"failed to import: {type(exc).__name__}: {exc}")
        return []
    classes = _effect_classes(module)
    if not classes:
        _warn(str(path), "defines no Effect subclass")
    return classes


def _effect_classes(module: ModuleType) -> list[type]:
    """Public Effect subclasses defined in ``module`` (not merely imported into it)."""
    return [obj for key, obj in vars(module).items()
            if inspect.isclass(obj) and issubclass(obj, Effect) and obj is not Effect
            and obj.__module__ == module.__name__ and not key.startswith("_")]


def _warn(source: str, reason: str) -> None:
    warnings.warn(f"rackqc effect plug-in {source}: {reason}", RuntimeWarning, stacklevel=3)
