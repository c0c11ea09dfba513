"""The example product, and variants of it with a [quality] section or other changes."""

from __future__ import annotations

from pathlib import Path

import pytest

from rackqc.domain.product import Product, parse_product

from qualityplant import quality_store  # noqa: F401 - fixture

PRODUCT_FILE = Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml"


@pytest.fixture
def product_with():
    """Product from the example file with TOML text appended, or with ``old`` replaced by ``new``."""

    def make(extra: str = "", replace: tuple[str, str] | None = None) -> Product:
        text = PRODUCT_FILE.read_text(encoding="utf-8")
        if replace:
            assert replace[0] in text
            text = text.replace(*replace)
        return parse_product(text + "\n" + extra, "test product")

    return make
