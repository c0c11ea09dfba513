"""The nightly stages, each data in, data out: ingest, compute, quality, diagnose (stages.py runs them)."""
