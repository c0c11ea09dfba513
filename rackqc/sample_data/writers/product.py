"""Product design files (``<product>.toml``), written as the engineering office keeps them.

Sections in the model's order, one ``key = value`` line each, floats as Python
writes them (``2.0``, ``0.06``), two-number bands as ``[150.0, 350.0]``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from rackqc.domain.product import Product


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)     # a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _table(name: str, table: Mapping[str, Any]) -> list[str]:
    lines = [f"[{name}]"]
    lines += [f"{key} = {_value(v)}" for key, v in table.items() if not isinstance(v, Mapping)]
    for key, v in table.items():
        if isinstance(v, Mapping):
            lines += _table(f"{name}.{key}", v)
    return lines


def product_toml(product: Product) -> str:
    """The TOML text of ``product``; ``parse_product`` of it gives ``product`` back."""
    lines: list[str] = []
    for name, section in product.model_dump().items():
        lines += _table(name, section)
    return "\n".join(lines) + "\n"


def write_product(path: str | Path, product: Product) -> Path:
    """Write ``product`` to ``path`` (a directory: ``<path>/<product id>.toml``), UTF-8, LF."""
    path = Path(path)
    if path.is_dir():
        path = path / f"{product.id}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(product_toml(product).encode("utf-8"))
    return path
