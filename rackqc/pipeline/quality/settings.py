"""The optional ``[quality]`` section of a product file: what the drawing may override.

Every key has a default, so a product file without the section grades and flags
as docs/quality.md describes. Unknown keys are errors: a misspelt override
would otherwise be silently ignored and the default used in its place.

```toml
[quality]
profile_evaluation_length_mm = 4.2   # L_alpha of f_Halpha, mm (default: active flank length)
reference_diameter_mm = 15.58        # d of the ISO 1328-1 formulas, mm (default: mating pinion's)
stroke_mm = 75.0                     # bench half stroke, the run covers -stroke..+stroke
min_stroke_fraction = 0.9            # a check needs data from -f*stroke to +f*stroke
max_gap_mm = 7.0                     # largest gap in rack position without data (default: one pitch)
reversal_exclusion_mm = 2.0          # samples this close to a stroke's turning point are left out

[quality.tolerances_um]              # replaces the ISO formula, classes 1..11, µm
single_pitch = [1.5, 2.0, 3.0, 4.1, 6.0, 8.0, 11, 16, 23, 33, 47]

[quality.sensor_ranges]              # plausible reading of each channel, canonical units
yoke_position = [-2000.0, 2000.0]
```
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from rackqc.domain.product import Product

#: ISO 1328-1:2013 flank tolerance classes, best first.
CLASSES = tuple(range(1, 12))

#: Characteristics that may carry a tolerance table, as named in ``[quality.tolerances_um]``.
CHARACTERISTICS = ("single_pitch", "cumulative_pitch", "profile_slope", "helix_slope")

#: Plausible readings (lo, hi) per bench channel, canonical units (records.CHANNEL_UNITS).
#: A value outside is a saturated, unplugged or faulty transducer (or a model
#: gone astray), not a gear property, so the check that reads it is unknown.
#: Wide on purpose: typical end-of-line transducers (±2 mm LVDT on the yoke,
#: 2.5 kN load cell, 20 N·m torque flange, a roll encoder whose zero is set
#: near 0 deg, a rack travel of a few hundred mm); a plant sets its own.
SENSOR_RANGES = {
    "rack_position": (-250.0, 250.0),     # mm
    "yoke_position": (-2000.0, 2000.0),   # µm
    "rack_roll": (-10.0, 10.0),           # deg
    "rack_force": (-2500.0, 2500.0),      # N
    "pinion_torque": (-20.0, 20.0),       # N·m
}


class QualitySettings(BaseModel):
    """Overrides from ``[quality]``; ``None`` means "derive from the drawing"."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    profile_evaluation_length_mm: float | None = Field(None, gt=0)
    reference_diameter_mm: float | None = Field(None, gt=0)
    tolerances_um: dict[str, tuple[float, ...]] = {}
    stroke_mm: float = Field(75.0, gt=0)
    min_stroke_fraction: float = Field(0.9, gt=0, le=1)
    max_gap_mm: float | None = Field(None, gt=0)
    reversal_exclusion_mm: float = Field(2.0, ge=0)
    sensor_ranges: dict[str, tuple[float, float]] = Field(default_factory=lambda: dict(SENSOR_RANGES))

    @field_validator("tolerances_um")
    @classmethod
    def _tables(cls, tables: dict[str, tuple[float, ...]]) -> dict[str, tuple[float, ...]]:
        for name, table in tables.items():
            if name not in CHARACTERISTICS:
                raise ValueError(f"unknown characteristic '{name}', expected one of {list(CHARACTERISTICS)}")
            if len(table) != len(CLASSES):
                raise ValueError(f"'{name}' needs {len(CLASSES)} values (classes 1..11), found {len(table)}")
            if not all(math.isfinite(v) and v > 0 for v in table):
                raise ValueError(f"'{name}' values must be finite and > 0 µm")
            # A finer class may never allow more than a coarser one, or
            # "smallest class that fits" would not be the best class.
            if any(b < a for a, b in zip(table, table[1:])):
                raise ValueError(f"'{name}' values must not decrease from class 1 to class 11")
        return tables

    @field_validator("sensor_ranges")
    @classmethod
    def _ranges(cls, ranges: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
        for name, (lo, hi) in ranges.items():
            if name not in SENSOR_RANGES:
                raise ValueError(f"unknown channel '{name}', expected one of {list(SENSOR_RANGES)}")
            if not lo < hi:
                raise ValueError(f"'{name}': lower bound {lo} must be below upper bound {hi}")
        # The file names only the channels it changes; the rest keep the defaults.
        return {**SENSOR_RANGES, **ranges}


def quality_settings(product: Product) -> QualitySettings:
    """The product's ``[quality]`` section, validated; raises ValueError naming the key."""
    raw = (product.model_extra or {}).get("quality", {})
    try:
        return QualitySettings.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(["quality", *(str(p) for p in err["loc"])])
        raise ValueError(f"product {product.id}: key '{key}': {err['msg']}") from exc
