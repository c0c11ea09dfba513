"""Product design files (``<product>.toml``): the drawing data the models need.

Validated with pydantic so that a missing or absurd value is an error naming
its key (``rack.normal_module_mm``), never a wrong prediction later.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from pydantic_core import PydanticCustomError

from rackqc.domain.errors import ReadError
from rackqc.domain.limits import MAX_MAGNITUDE

#: A number a design can hold: finite (TOML writes ``inf`` and ``nan``) and within the readers' one bound.
Plausible = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)


class ProductInfo(_Section):
    id: str = Field(min_length=1)


class RackDesign(_Section):
    normal_module_mm: float = Field(gt=0, le=20)
    normal_pressure_angle_deg: float = Field(gt=5, lt=45)
    helix_angle_deg: float = Field(ge=0, lt=45)
    face_width_mm: float = Field(gt=0, le=200)
    diameter_mm: float = Field(gt=0, le=200)
    back_to_root_mm: float = Field(gt=0, le=200)
    dedendum_mm: float = Field(gt=0, le=20)
    tooth_spaces: int = Field(ge=2, le=200)
    ball_diameter_mm: float = Field(gt=0, le=50)


class PinionDesign(_Section):
    teeth: int = Field(ge=3, le=60)
    helix_angle_deg: float = Field(ge=0, lt=45)


class YokeDesign(_Section):
    preload_N: float = Field(gt=0, le=MAX_MAGNITUDE)
    spring_rate_N_per_mm: float = Field(gt=0, le=MAX_MAGNITUDE)


class FrictionDesign(_Section):
    yoke_mu: float = Field(ge=0, lt=1)
    bush_force_N: float = Field(ge=0, le=MAX_MAGNITUDE)
    mesh_mu: float = Field(ge=0, lt=1)


class Limits(_Section):
    yoke_clearance_max_um: float = Field(gt=0, le=MAX_MAGNITUDE)
    rack_force_N: tuple[Plausible, Plausible]
    pinion_torque_Nm: tuple[Plausible, Plausible]
    roll_pp_max_deg: float = Field(gt=0, le=MAX_MAGNITUDE)
    iso1328_grade_max: int = Field(ge=1, le=11)

    @field_validator("rack_force_N", "pinion_torque_Nm", mode="before")
    @classmethod
    def _band_as_tuple(cls, band):
        # TOML and JSON have arrays, not tuples; strict validation of a file would refuse the list.
        return tuple(band) if isinstance(band, list) else band

    @field_validator("rack_force_N", "pinion_torque_Nm")
    @classmethod
    def _band_ordered(cls, band: tuple[float, float]) -> tuple[float, float]:
        lo, hi = band
        if not lo < hi:
            raise PydanticCustomError("band_order", "lower bound {lo} is not below upper bound {hi}",
                                      {"lo": lo, "hi": hi, "expected": "[lower, upper] with lower < upper"})
        return band


class Product(BaseModel):
    """One gear design. Angles in deg, lengths in mm, as in the file."""

    model_config = ConfigDict(extra="allow", frozen=True)

    product: ProductInfo
    rack: RackDesign
    pinion: PinionDesign
    yoke: YokeDesign
    friction: FrictionDesign
    limits: Limits

    @property
    def id(self) -> str:
        return self.product.id

    @property
    def transverse_pitch_mm(self) -> float:
        """Axial distance between tooth spaces, pi m_n / cos(beta)."""
        return math.pi * self.rack.normal_module_mm / math.cos(math.radians(self.rack.helix_angle_deg))

    @property
    def travel_per_rev_mm(self) -> float:
        """Rack travel per pinion revolution, z_pinion pi m_n / cos(beta) (physics.md)."""
        return self.pinion.teeth * self.transverse_pitch_mm


def parse_product(text: str, source: str = "<string>") -> Product:
    """Parse and validate the TOML text of a product design file."""
    try:
        raw = tomllib.loads(text)
    except RecursionError:
        # tomllib recurses per nested array or inline table; Python's limit ends it, not the file.
        raise ReadError(source, f"line {_deepest_line(text)}", "arrays or tables nested too deep to read",
                        "a product design, nested a few levels at most") from None
    except tomllib.TOMLDecodeError as exc:
        # Python 3.11's TOMLDecodeError carries the position only in its text: "(at line 3, column 7)".
        found = re.search(r"line (\d+)", str(exc))
        raise ReadError(source, f"line {found.group(1)}" if found else "TOML", str(exc),
                        "a valid TOML document") from exc
    try:
        # Strict: a file saying teeth = true or "2.0" is wrong, not 1 tooth or 2 mm (issue 16, item 6).
        return Product.model_validate(raw, strict=True)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        found = err.get("input")
        problem = f"{err['msg']}" + ("" if err["type"] == "missing" else f", found {found!r}")
        raise ReadError(source, f"key '{key}'", problem, _expectation(err)) from exc


def _deepest_line(text: str) -> int:
    """1-based line where bracket nesting is deepest (strings not told apart: only for the message)."""
    depth = deepest = line = at = 0
    for ch in text:
        line += ch == "\n"
        depth += (ch in "[{") - (ch in "]}")
        if depth > deepest:
            deepest, at = depth, line
    return at + 1


def _expectation(err: dict) -> str:
    ctx = err.get("ctx") or {}
    if "expected" in ctx:
        return ctx["expected"]
    bounds = [f"{op} {ctx[k]}" for k, op in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")) if k in ctx]
    if bounds:
        return "a value " + " and ".join(bounds)
    if err["type"] == "missing":
        return "this key in the product file"
    # pydantic says what it wanted: "Input should be a valid number, ..."
    return err["msg"].removeprefix("Input should be ")


class StoredDesignInvalid(ValueError):
    """A product design in the store that no longer validates (the message names the product and key)."""


def stored_product(product_id: str, design: dict | None) -> Product:
    """The Product of a design the store holds (``products.design``), or StoredDesignInvalid saying
    why not: no design file ingested (None), or the first key that does not validate."""
    if design is None:
        raise StoredDesignInvalid(f"product {product_id!r} is unknown: no design file was ingested")
    try:
        return Product.model_validate(design)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise StoredDesignInvalid(f"product {product_id!r}: the stored design does not validate: key "
                                  f"'{'.'.join(str(p) for p in first['loc'])}': {first['msg']}") from exc


def read_product(path: str | Path) -> Product:
    """Read ``<product>.toml``; raises :class:`ReadError` naming the bad key."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ReadError(path, f"byte {exc.start}", "not UTF-8 text", "a UTF-8 TOML file") from exc
    return parse_product(text, str(path))
