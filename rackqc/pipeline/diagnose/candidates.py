"""The candidate effects of a diagnosis: from the registry, by name, class or instance."""

from __future__ import annotations

import os
from typing import Iterable, Mapping, Sequence

from rackqc.domain.product import Product
from rackqc.effects.base import Effect
from rackqc.effects.builtin import for_product
from rackqc.effects.registry import available_effects

EffectSpec = str | type[Effect] | Effect


def resolve_effects(effects: Iterable[EffectSpec] | Mapping[str, type[Effect]] | None, product: Product,
                    plugins: Sequence[str | os.PathLike] | None = None) -> list[Effect]:
    """Effect instances fitted to ``product`` (per-tooth effects get one parameter per pinion tooth).

    None: every registered effect (:func:`rackqc.effects.registry.available_effects`).
    Otherwise names (looked up in the registry), Effect classes or instances.
    """
    if effects is None:
        effects = available_effects(plugins).values()
    elif isinstance(effects, Mapping):
        effects = effects.values()
    registry = None
    out: dict[str, Effect] = {}
    for spec in effects:
        if isinstance(spec, str):
            registry = registry if registry is not None else available_effects(plugins)
            if spec not in registry:
                raise ValueError(f"unknown effect '{spec}'; registered effects are {sorted(registry)}")
            spec = registry[spec]
        instance = spec if isinstance(spec, Effect) else for_product(spec, product)
        out.setdefault(instance.name, instance)
    return list(out.values())
