"""Fixtures of the tolerance-design tests: tests/toleranceplant.py."""

from toleranceplant import generated_plant, plant_store, plant_store_pg, product, racks  # noqa: F401 - fixtures
