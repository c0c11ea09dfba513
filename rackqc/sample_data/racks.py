"""Racks as the plant makes them, and as its CMMs see them.

True racks
    Every rack belongs to a heat-treatment batch. The batch sets a systematic
    distortion: a helix offset and a helix drift along y (both flanks), a
    systematic L/R helix difference, pressure-angle offsets per flank and a
    drift along y, an over-ball offset and drift along y (plus a slow drift of
    the over-ball from batch to batch: tool wear). Each rack adds its own small
    offsets and per-space scatter of the sizes the example reports show:
    helix σ 0.008°, pressure angle σ 0.033°, single pitch σ 2.6 µm, over-ball
    σ 2.7 µm. About one rack in a hundred has a damaged space (an over-ball
    bump of 10–25 µm at one space). Tooth-space positions are nominal.

CMM reports
    A report is the true rack plus the CMM's own measurement scatter
    (:data:`CMM_SCATTER`, one draw per value); the position is reported at
    its nominal, as the example reports do. A *suspect* report also carries
    one gross error (dirt on the probe), which is why such a rack is measured
    again.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.sample_data.design import FORM_MAX_UM, TOLERANCES, overball_nominal_mm, space_positions_mm
from rackqc.sample_data.writers import Characteristic

#: One σ of the CMM's measurement scatter, per kind (its file unit: deg, µm, mm).
CMM_SCATTER = {"HELIX": 0.001, "PRESS": 0.006, "PITCH": 0.4, "OVERBALL": 0.0008, "FORM": 0.3}
#: One σ of the per-space manufacturing scatter.
SPACE_SCATTER = {"HELIX": 0.008, "PRESS": 0.033, "PITCH": 2.6, "OVERBALL": 0.0027}
#: One σ of the per-rack offsets within a batch.
RACK_SCATTER = {"HELIX": 0.004, "PRESS": 0.015, "OVERBALL": 0.0015}
#: Share of racks with a damaged space, and the size of the over-ball bump there (mm).
DAMAGE_SHARE = 0.01
DAMAGE_MM = (0.010, 0.025)
#: Gross error of a suspect report, per kind it may hit (file unit).
OUTLIER_SIZE = {"HELIX_L": 0.04, "HELIX_R": 0.04, "PRESS_L": 0.15, "PRESS_R": 0.15, "OVERBALL": 0.02}


@dataclass(frozen=True)
class Batch:
    """Heat-treatment distortion shared by a batch (deg, mm; slopes: first to last space)."""

    name: str
    helix_offset_deg: float
    helix_slope_deg: float
    helix_lr_deg: float
    press_l_offset_deg: float
    press_r_offset_deg: float
    press_slope_deg: float
    overball_offset_mm: float
    overball_slope_mm: float

    def as_dict(self) -> dict:
        return {k: (v if isinstance(v, str) else round(v, 7)) for k, v in asdict(self).items()}


def draw_batch(name: str, number: int, rng: np.random.Generator) -> Batch:
    """The distortion of the ``number``-th batch (0-based)."""
    return Batch(
        name=name,
        helix_offset_deg=rng.normal(-0.004, 0.006),
        helix_slope_deg=rng.normal(0.0, 0.012),
        helix_lr_deg=rng.normal(0.0, 0.004),
        press_l_offset_deg=rng.normal(0.01, 0.03),
        press_r_offset_deg=rng.normal(-0.01, 0.03),
        press_slope_deg=rng.normal(0.0, 0.03),
        overball_offset_mm=rng.normal(0.0, 0.002) - 0.0003 * number,     # tool wear
        overball_slope_mm=rng.normal(0.0, 0.006),
    )


@dataclass(frozen=True)
class TrueRack:
    """A rack as made: the geometry the bench feels, and its flank form (µm)."""

    serial: str
    batch: str
    geometry: RackGeometry
    form_l_um: np.ndarray
    form_r_um: np.ndarray
    damaged_space: int | None = None       # 1-based

    def as_dict(self) -> dict:
        g = self.geometry
        arrays = {"helix_l_deg": g.helix_l_deg, "helix_r_deg": g.helix_r_deg, "press_l_deg": g.press_l_deg,
                  "press_r_deg": g.press_r_deg, "pitch_um": g.pitch_um, "overball_dev_mm": g.overball_dev_mm}
        return {"batch": self.batch, "damaged_space": self.damaged_space,
                "true": {k: [round(float(x), 7) for x in v] for k, v in arrays.items()}}


def scattered_rack(product: Product, rng: np.random.Generator, sigma: dict = SPACE_SCATTER) -> RackGeometry:
    """The perfect rack with every space's helix, pressure angle, pitch and over-ball deviating
    independently by σ of its kind (``sigma``, keys as :data:`SPACE_SCATTER`): a rack of one
    production spread, without the batch and rack offsets of :func:`make_rack`."""
    base = RackGeometry.perfect(product)
    n = base.n_spaces
    return base.with_changes(
        helix_l_deg=base.helix_l_deg + rng.normal(0, sigma["HELIX"], n),
        helix_r_deg=base.helix_r_deg + rng.normal(0, sigma["HELIX"], n),
        press_l_deg=base.press_l_deg + rng.normal(0, sigma["PRESS"], n),
        press_r_deg=base.press_r_deg + rng.normal(0, sigma["PRESS"], n),
        pitch_um=np.r_[0.0, rng.normal(0, sigma["PITCH"], n - 1)],     # space 01 has no predecessor
        overball_dev_mm=rng.normal(0, sigma["OVERBALL"], n))


def make_rack(product: Product, serial: str, batch: Batch, rng: np.random.Generator) -> TrueRack:
    """One true rack of ``batch``."""
    n = product.rack.tooth_spaces
    x = np.linspace(-0.5, 0.5, n)            # slope terms span first to last space
    beta, alpha = product.rack.helix_angle_deg, product.rack.normal_pressure_angle_deg
    helix = beta + batch.helix_offset_deg + batch.helix_slope_deg * x + rng.normal(0, RACK_SCATTER["HELIX"])
    helix_l = helix - batch.helix_lr_deg / 2 + rng.normal(0, SPACE_SCATTER["HELIX"], n)
    helix_r = helix + batch.helix_lr_deg / 2 + rng.normal(0, SPACE_SCATTER["HELIX"], n)
    press = batch.press_slope_deg * x
    press_l = alpha + batch.press_l_offset_deg + press + rng.normal(0, RACK_SCATTER["PRESS"]) \
        + rng.normal(0, SPACE_SCATTER["PRESS"], n)
    press_r = alpha + batch.press_r_offset_deg + press + rng.normal(0, RACK_SCATTER["PRESS"]) \
        + rng.normal(0, SPACE_SCATTER["PRESS"], n)
    pitch = rng.normal(0, SPACE_SCATTER["PITCH"], n)
    pitch[0] = 0.0                           # space 01 has no predecessor
    overball = (batch.overball_offset_mm + batch.overball_slope_mm * x + rng.normal(0, RACK_SCATTER["OVERBALL"])
                + rng.normal(0, SPACE_SCATTER["OVERBALL"], n))
    damaged = None
    if rng.random() < DAMAGE_SHARE:
        damaged = int(rng.integers(n)) + 1
        overball[damaged - 1] += rng.uniform(*DAMAGE_MM)
    form_l, form_r = (np.abs(rng.normal(2.5, 0.8, n)) for _ in range(2))
    geometry = RackGeometry(space_positions_mm(product), helix_l, helix_r, press_l, press_r, pitch, overball)
    return TrueRack(serial, batch.name, geometry, form_l, form_r, damaged)


#: Kinds of one tooth space, in the order CMM programs report them.
SPACE_KINDS = ("POS", "HELIX_L", "HELIX_R", "PRESS_L", "PRESS_R", "PITCH", "OVERBALL")
FORM_KINDS = ("FORM_L", "FORM_R")


def characteristics(product: Product, pitch_unit: str = "µm", angle_unit: str = "deg",
                    form: bool = False) -> list[Characteristic]:
    """The characteristic list of a rack report, per space in :data:`SPACE_KINDS` order (PITCH from 02)."""
    positions = space_positions_mm(product)
    nominal = {"HELIX": product.rack.helix_angle_deg, "PRESS": product.rack.normal_pressure_angle_deg,
               "PITCH": 0.0, "OVERBALL": overball_nominal_mm(product)}
    units = {"POS": "mm", "HELIX": angle_unit, "PRESS": angle_unit, "PITCH": pitch_unit, "OVERBALL": "mm"}
    out = []
    for j, y in enumerate(positions, start=1):
        for kind in _kinds(j, form):
            base = kind.split("_")[0]
            key = f"{kind}_{j:02d}"
            if base == "POS":
                out.append(Characteristic(key, "mm", float(y)))
            elif base == "FORM":
                out.append(Characteristic(key, pitch_unit, 0.0, None, FORM_MAX_UM))
            else:
                tol = TOLERANCES[base]
                out.append(Characteristic(key, units[base], nominal[base], nominal[base] - tol, nominal[base] + tol))
    return out


def _kinds(space: int, form: bool) -> tuple[str, ...]:
    kinds = SPACE_KINDS if space > 1 else tuple(k for k in SPACE_KINDS if k != "PITCH")
    return kinds + FORM_KINDS if form else kinds


def measure(product: Product, rack: TrueRack, rng: np.random.Generator, form: bool = False,
            outlier: bool = False) -> tuple[list[float], dict | None]:
    """The values one CMM run reports for ``rack``, in :func:`characteristics` order.

    Returns the values (file units: mm, deg, µm) and, for a suspect report,
    the gross error it carries (``{"key", "error"}``), else None.
    """
    g = rack.geometry
    ob_nominal = overball_nominal_mm(product)
    per_kind = {
        "POS": g.position_mm,
        "HELIX_L": g.helix_l_deg + rng.normal(0, CMM_SCATTER["HELIX"], g.n_spaces),
        "HELIX_R": g.helix_r_deg + rng.normal(0, CMM_SCATTER["HELIX"], g.n_spaces),
        "PRESS_L": g.press_l_deg + rng.normal(0, CMM_SCATTER["PRESS"], g.n_spaces),
        "PRESS_R": g.press_r_deg + rng.normal(0, CMM_SCATTER["PRESS"], g.n_spaces),
        "PITCH": g.pitch_um + rng.normal(0, CMM_SCATTER["PITCH"], g.n_spaces),
        "OVERBALL": ob_nominal + g.overball_dev_mm + rng.normal(0, CMM_SCATTER["OVERBALL"], g.n_spaces),
        "FORM_L": np.abs(rack.form_l_um + rng.normal(0, CMM_SCATTER["FORM"], g.n_spaces)),
        "FORM_R": np.abs(rack.form_r_um + rng.normal(0, CMM_SCATTER["FORM"], g.n_spaces)),
    }
    gross = None
    if outlier:
        kind = list(OUTLIER_SIZE)[int(rng.integers(len(OUTLIER_SIZE)))]
        space = int(rng.integers(g.n_spaces))
        error = OUTLIER_SIZE[kind] * rng.choice([-1.0, 1.0]) * rng.uniform(0.7, 1.3)
        per_kind[kind] = per_kind[kind].copy()
        per_kind[kind][space] += error
        gross = {"key": f"{kind}_{space + 1:02d}", "error": round(float(error), 6)}
    values = [float(per_kind[kind][j - 1]) for j in range(1, g.n_spaces + 1) for kind in _kinds(j, form)]
    return values, gross
