"""Rack quality: ISO 1328-1 flank deviations and classes, and the functional flags of seed §3 (docs/quality.md)."""
