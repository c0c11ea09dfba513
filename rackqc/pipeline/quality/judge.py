"""Rows of the stored quality tables from data: classes of CMM reports, flags of gear sets.

Pure functions of frames, products and arrays; :mod:`rackqc.pipeline.quality.run`
reads their inputs from the store and writes what they return
(``rackqc.db.models.RackQuality``, ``rackqc.db.models.QualityFlag`` columns).

Predicted flags come from the CMM alone: the analytical model run on the
product's nominal bench cycle (``Kinematics.rack_drive`` / ``pinion_drive`` over
``[quality] stroke_mm``, sampled at :data:`NOMINAL_RATE_HZ`), not on the motion a bench run later recorded, so a
gear set gets them as soon as its rack is measured and they say before the
bench which racks will fail it.
"""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.analytical import predict_population
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.quality.deviations import rack_deviations
from rackqc.pipeline.quality.flags import CHECK_CHANNEL, Flag, functional_flags, gear_set_flags
from rackqc.pipeline.quality.iso1328 import class_from_table, pinion_reference_diameter_mm, rack_grades
from rackqc.pipeline.quality.settings import CHARACTERISTICS, quality_settings

#: rack_quality deviation column -> (RackDeviations field, the characteristic whose table grades it).
DEVIATION_COLUMNS = {
    "single_pitch": ("single_pitch_um", "single_pitch"),
    "cumulative_pitch": ("cumulative_pitch_um", "cumulative_pitch"),
    "helix_slope_l": ("helix_slope_l_um", "helix_slope"),
    "helix_slope_r": ("helix_slope_r_um", "helix_slope"),
    "profile_slope_l": ("profile_slope_l_um", "profile_slope"),
    "profile_slope_r": ("profile_slope_r_um", "profile_slope"),
}
#: Which nominal run predicts which checks: the channels each bench test records.
NOMINAL_TESTS = {"rack_drive": ("yoke_position", "rack_force", "rack_roll"), "pinion_drive": ("pinion_torque",)}
NO_RUN = "no bench run of the gear set in the store yet"
#: Samples per second of the nominal cycles: about 0.25 mm of rack travel apart, 28 to a tooth
#: space, fine enough for a peak-to-peak and a fifth of the samples of a bench log.
NOMINAL_RATE_HZ = 20.0


def rack_quality_rows(product: Product, racks: Mapping[int, RackGeometry]) -> list[dict]:
    """rack_quality rows of CMM reports (report id -> its rack), graded in one vectorised pass.

    A drawing outside the ISO 1328-1 scope without tables gives rows with ``error`` and no classes.
    """
    ids = list(racks)
    if not ids:
        return []
    try:
        deviations = rack_deviations(product, [racks[i] for i in ids])
        grades = rack_grades(product, deviations)
    except ValueError as exc:
        return [_error_row(i, product.id, str(exc)) for i in ids]
    tables = quality_settings(product).tolerances_um
    common = {"product_id": product.id, "reference_diameter_mm": pinion_reference_diameter_mm(product),
              "profile_evaluation_length_mm": deviations.profile_evaluation_length_mm, "error": None,
              "tolerance_source": {c: "product table" if c in tables else "iso1328-1:2013" for c in CHARACTERISTICS}}
    columns = {}
    for name, (field, characteristic) in DEVIATION_COLUMNS.items():
        values = np.atleast_1d(getattr(deviations, field))
        columns[f"{name}_um"] = values
        columns[f"{name}_class"] = class_from_table(values, grades.tables_um[characteristic])
    columns["overall_class"] = np.atleast_1d(grades.overall)
    return [{"cmm_report_id": int(i), **common, **{k: _number(v[n], k.endswith("_class")) for k, v in columns.items()}}
            for n, i in enumerate(ids)]


def _error_row(report_id: int, product_id: str, error: str) -> dict:
    row = {"cmm_report_id": int(report_id), "product_id": product_id, "reference_diameter_mm": None,
           "profile_evaluation_length_mm": None, "tolerance_source": {}, "error": error}
    for name in DEVIATION_COLUMNS:
        row[f"{name}_um"] = row[f"{name}_class"] = None
    return row | {"overall_class": None}


def _number(value, integer: bool):
    if value is None or not np.isfinite(value):
        return None
    return int(value) if integer else float(value)


def predicted_flags(product: Product, racks: list[RackGeometry], iso_classes: Iterable[float | None],
                    source: str) -> list[list[Flag]]:
    """Per rack, the flags the analytical model predicts on the nominal bench cycle."""
    if not racks:
        return []
    stroke = quality_settings(product).stroke_mm
    cycles = {"rack_drive": Kinematics.rack_drive(product, stroke, rate_hz=NOMINAL_RATE_HZ),
              "pinion_drive": Kinematics.pinion_drive(product, stroke, rate_hz=NOMINAL_RATE_HZ)}
    channels = {test: _predict(product, racks, kin) for test, kin in cycles.items()}
    out = []
    for n, iso_class in enumerate(iso_classes):
        per_run = []
        for test, kin in cycles.items():
            predicted = {c: channels[test][c][n] for c in NOMINAL_TESTS[test]}
            run = {**predicted, "rack_position": kin.rack_position_mm, "direction": kin.direction}
            per_run.append((run, functional_flags(product, run, source=source, iso_class=iso_class)))
        out.append([flag for _, flag in gear_set_flags(per_run)])
    return out


def _predict(product: Product, racks: list[RackGeometry], kin: Kinematics) -> dict[str, np.ndarray]:
    """Predicted channels, arrays (n_racks, n_samples); a rack the model cannot take gives NaN rows,
    which the flags read as uncovered strokes (unknown)."""
    n = len(kin.rack_position_mm)
    try:
        return {c: np.atleast_2d(v) for c, v in predict_population(product, racks, kin).channels().items()}
    except (ValueError, FloatingPointError):
        pass
    rows = []
    for rack in racks:   # the population pass refused one rack: find it, keep the others
        try:
            rows.append(predict_population(product, [rack], kin).channels())
        except (ValueError, FloatingPointError):
            rows.append(None)
    names = next((r.keys() for r in rows if r is not None), CHECK_CHANNEL.values())
    return {c: np.vstack([np.full(n, np.nan) if r is None else np.atleast_2d(r[c]) for r in rows]) for c in names}


def measured_flags(product: Product, runs: list[tuple[int, Mapping[str, np.ndarray]]],
                   iso_class: float | None) -> list[tuple[int | None, Flag]]:
    """The gear set's flags from its latest runs ((bench run id, column -> samples) each), with the run
    each came from."""
    if not runs:
        flags = functional_flags(product, {}, iso_class=iso_class)
        return [(None, f if f.check not in CHECK_CHANNEL else
                 Flag(f.check, "unknown", None, f.limit, f.unit, f.source, NO_RUN)) for f in flags]
    per_run = []
    for _, samples in runs:
        channels = {c: samples[c] for c in (*CHECK_CHANNEL.values(), "rack_position", "direction") if c in samples}
        per_run.append((channels, functional_flags(product, channels, iso_class=iso_class)))
    return [(None if flag.check not in CHECK_CHANNEL else runs[k][0], flag) for k, flag in gear_set_flags(per_run)]


def flag_row(rack_serial: str, gear_set_serial: str | None, flag: Flag, *, bench_run_id: int | None = None, model_version_id: int | None = None,
             cmm_report_id: int | None = None) -> dict:
    """A quality_flags row: a band's (min, max) in value_lo/value_hi, a single value in value."""
    band = isinstance(flag.value, tuple)
    return {"rack_serial": rack_serial, "gear_set_serial": gear_set_serial, "check_name": flag.check, "source": flag.source.split(":")[0],
            "status": flag.status, "value": None if band or flag.value is None else float(flag.value),
            "value_lo": float(flag.value[0]) if band else None, "value_hi": float(flag.value[1]) if band else None,
            "limit_lo": None if flag.limit[0] is None else float(flag.limit[0]), "limit_hi": float(flag.limit[1]),
            "unit": flag.unit, "model_version_id": model_version_id, "bench_run_id": bench_run_id,
            "cmm_report_id": cmm_report_id, "reason": flag.reason}
