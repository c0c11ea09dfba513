"""Stored quality: rack classes, gear-set flags, and the SQL views of quality statistics.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14

Tables written out like 0001; names as rackqc.db.models.NAMING_CONVENTION makes them.
The views are plain SQL that SQLite (3.35+, built with its math functions, for
SQRT) and PostgreSQL both run unchanged: no date functions (the bench day is a
stored column), no LEAST/GREATEST (CASE instead), no STDDEV (two passes over the
deviations, then SQRT), every division guarded against zero (PostgreSQL raises
where SQLite answers NULL). docs/queries.md shows what they answer.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

CHECKS = ("yoke_clearance", "rack_force", "pinion_torque", "rack_roll", "iso1328_grade")
UNUSABLE_ATTRIBUTES = "129, 255, 256"   # DFQ attributes of a value that is not a measurement


def _status_column(check: str) -> str:
    return f"MAX(CASE WHEN f.source = 'measured' AND f.check_name = '{check}' THEN f.status END) AS {check}"


def _verdict(source: str) -> str:
    # A gear set fails if any check fails, is unknown if any is unknown, and passes only if all pass.
    def count(status: str) -> str:
        return f"SUM(CASE WHEN f.source = '{source}' AND f.status = '{status}' THEN 1 ELSE 0 END)"

    return (f"CASE WHEN {count('fail')} > 0 THEN 'fail' WHEN {count('unknown')} > 0 THEN 'unknown' "
            f"WHEN {count('pass')} > 0 THEN 'pass' END AS {source}_verdict")


def _rms(column: str, run: str, name: str) -> str:
    # 0002 spelt some columns with capitals (force_rms_N): PostgreSQL keeps them only quoted.
    return (f"(SELECT p.{column} FROM predictions p JOIN model_versions mv ON mv.id = p.model_version_id "
            f"WHERE p.bench_run_id = g.{run} AND p.status = 'ok' AND mv.name = 'analytical') AS {name}")


VIEWS = {
    # One row per judged gear set, or rack not yet assembled (gear_set_serial NULL): where it was
    # made and tested, its class, each measured check, both verdicts, and how far the analytical
    # baseline misses its latest runs (RMS of measured − predicted after one offset per run, as the
    # compute stage stores it).
    "gear_set_summary": f"""
SELECT g.rack_serial, g.gear_set_serial, g.product_id, g.cmm_report_id, r.batch, g.station, g.tested_on,
       q.overall_class,
       {", ".join(_status_column(c) for c in CHECKS)},
       {_verdict("measured")},
       {_verdict("predicted")},
       SUM(CASE WHEN f.source = 'measured' AND f.status = 'fail' THEN 1 ELSE 0 END) AS n_measured_fail,
       SUM(CASE WHEN f.source = 'measured' AND f.status = 'unknown' THEN 1 ELSE 0 END) AS n_measured_unknown,
       SUM(CASE WHEN f.source = 'predicted' AND f.status = 'fail' THEN 1 ELSE 0 END) AS n_predicted_fail,
       g.rack_drive_run_id, g.pinion_drive_run_id,
       {_rms("yoke_rms_um", "rack_drive_run_id", "yoke_rms_um")},
       {_rms("roll_rms_deg", "rack_drive_run_id", "roll_rms_deg")},
       {_rms('"force_rms_N"', "rack_drive_run_id", "force_rms_n")},
       {_rms('"torque_rms_Nm"', "pinion_drive_run_id", "torque_rms_nm")}
FROM gear_set_quality g
LEFT JOIN cmm_reports r ON r.id = g.cmm_report_id
LEFT JOIN rack_quality q ON q.cmm_report_id = g.cmm_report_id
LEFT JOIN quality_flags f ON f.rack_serial = g.rack_serial
GROUP BY g.rack_serial, g.gear_set_serial, g.product_id, g.cmm_report_id, r.batch, g.station, g.tested_on,
         q.overall_class, g.rack_drive_run_id, g.pinion_drive_run_id""",

    # Bench-tested gear sets per day, product, station and rack batch, by their measured verdict.
    "quality_yield": """
SELECT tested_on, product_id, station, batch, COUNT(*) AS n_gear_sets,
       SUM(CASE WHEN measured_verdict = 'pass' THEN 1 ELSE 0 END) AS n_pass,
       SUM(CASE WHEN measured_verdict = 'fail' THEN 1 ELSE 0 END) AS n_fail,
       SUM(CASE WHEN measured_verdict = 'unknown' THEN 1 ELSE 0 END) AS n_unknown,
       CAST(SUM(CASE WHEN measured_verdict = 'pass' THEN 1 ELSE 0 END) AS DOUBLE PRECISION) / COUNT(*)
           AS yield_fraction
FROM gear_set_summary
WHERE tested_on IS NOT NULL
GROUP BY tested_on, product_id, station, batch""",

    # Flags per check, source and status, with the dimensions a selection filters on.
    "flag_counts": """
SELECT g.tested_on, g.product_id, g.station, r.batch, f.check_name, f.source, f.status, COUNT(*) AS n
FROM quality_flags f
JOIN gear_set_quality g ON g.rack_serial = f.rack_serial
LEFT JOIN cmm_reports r ON r.id = g.cmm_report_id
GROUP BY g.tested_on, g.product_id, g.station, r.batch, f.check_name, f.source, f.status""",

    # Process capability per product, rack batch and CMM characteristic kind, over the report each
    # gear set was judged from (a re-measured rack counts once): deviations from nominal against the
    # DFQ tolerance (limit − nominal). Two passes, so the variance never goes negative by cancellation.
    "cmm_capability": f"""
WITH deviations AS (
    SELECT g.product_id, r.batch, v.kind, v.unit, v.value - v.nominal AS dev,
           v.lower_limit - v.nominal AS lower_tol, v.upper_limit - v.nominal AS upper_tol
    FROM gear_set_quality g
    JOIN cmm_reports r ON r.id = g.cmm_report_id
    JOIN cmm_values v ON v.report_id = r.id
    WHERE v.value IS NOT NULL AND v.nominal IS NOT NULL AND v.lower_limit IS NOT NULL
      AND v.upper_limit IS NOT NULL AND v.attribute NOT IN ({UNUSABLE_ATTRIBUTES})
),
moments AS (
    SELECT product_id, batch, kind, MIN(unit) AS unit, COUNT(*) AS n, AVG(dev) AS mean_dev,
           MIN(lower_tol) AS lower_tol, MAX(upper_tol) AS upper_tol
    FROM deviations GROUP BY product_id, batch, kind
),
spread AS (
    SELECT m.product_id, m.batch, m.kind, m.unit, m.n, m.mean_dev, m.lower_tol, m.upper_tol,
           SUM((d.dev - m.mean_dev) * (d.dev - m.mean_dev)) / NULLIF(m.n - 1, 0) AS variance
    FROM moments m
    JOIN deviations d ON d.product_id = m.product_id AND d.kind = m.kind
                     AND (d.batch = m.batch OR (d.batch IS NULL AND m.batch IS NULL))
    GROUP BY m.product_id, m.batch, m.kind, m.unit, m.n, m.mean_dev, m.lower_tol, m.upper_tol
)
SELECT product_id, batch, kind, unit, n, mean_dev, variance,
       CASE WHEN variance > 0 THEN SQRT(variance) END AS std_dev, lower_tol, upper_tol,
       CASE WHEN variance > 0 THEN (upper_tol - lower_tol) / (6 * SQRT(variance)) END AS cp,
       CASE WHEN variance > 0 THEN
            (CASE WHEN upper_tol - mean_dev < mean_dev - lower_tol THEN upper_tol - mean_dev
                  ELSE mean_dev - lower_tol END) / (3 * SQRT(variance)) END AS cpk
FROM spread""",

    # Per model version and test: runs predicted, failed, and the model error per channel.
    "model_error_by_version": """
SELECT mv.name AS model_version, mv.model, b.test,
       SUM(CASE WHEN p.status = 'ok' THEN 1 ELSE 0 END) AS n_ok,
       SUM(CASE WHEN p.status = 'error' THEN 1 ELSE 0 END) AS n_error,
       AVG(p.yoke_rms_um) AS yoke_rms_mean_um, MAX(p.yoke_rms_um) AS yoke_rms_max_um,
       AVG(p.roll_rms_deg) AS roll_rms_mean_deg, MAX(p.roll_rms_deg) AS roll_rms_max_deg,
       AVG(p."force_rms_N") AS force_rms_mean_n, MAX(p."force_rms_N") AS force_rms_max_n,
       AVG(p."torque_rms_Nm") AS torque_rms_mean_nm, MAX(p."torque_rms_Nm") AS torque_rms_max_nm
FROM predictions p
JOIN model_versions mv ON mv.id = p.model_version_id
JOIN bench_runs b ON b.id = p.bench_run_id
GROUP BY mv.id, mv.name, mv.model, b.test""",

    # How often the CMM-only prediction got the bench verdict right: per check and model version,
    # gear sets by predicted and measured status (only gear sets that reached the bench).
    "flag_agreement": """
SELECT p.check_name, mv.name AS model_version, p.status AS predicted_status, m.status AS measured_status,
       COUNT(*) AS n
FROM quality_flags p
JOIN quality_flags m ON m.rack_serial = p.rack_serial AND m.check_name = p.check_name
                    AND m.source = 'measured'
JOIN gear_set_quality g ON g.rack_serial = p.rack_serial
JOIN model_versions mv ON mv.id = p.model_version_id
WHERE p.source = 'predicted' AND g.tested_on IS NOT NULL
GROUP BY p.check_name, mv.name, p.status, m.status""",
}

#: Views that read other views are created after them and dropped before them.
VIEW_ORDER = ("gear_set_summary", "quality_yield", "flag_counts", "cmm_capability",
              "model_error_by_version", "flag_agreement")


def upgrade() -> None:
    op.create_table(
        "rack_quality",
        sa.Column("cmm_report_id", sa.Integer(), nullable=False),
        sa.Column("product_id", sa.String(length=64), nullable=False),
        sa.Column("single_pitch_um", sa.Float(), nullable=True),
        sa.Column("cumulative_pitch_um", sa.Float(), nullable=True),
        sa.Column("helix_slope_l_um", sa.Float(), nullable=True),
        sa.Column("helix_slope_r_um", sa.Float(), nullable=True),
        sa.Column("profile_slope_l_um", sa.Float(), nullable=True),
        sa.Column("profile_slope_r_um", sa.Float(), nullable=True),
        sa.Column("single_pitch_class", sa.Integer(), nullable=True),
        sa.Column("cumulative_pitch_class", sa.Integer(), nullable=True),
        sa.Column("helix_slope_l_class", sa.Integer(), nullable=True),
        sa.Column("helix_slope_r_class", sa.Integer(), nullable=True),
        sa.Column("profile_slope_l_class", sa.Integer(), nullable=True),
        sa.Column("profile_slope_r_class", sa.Integer(), nullable=True),
        sa.Column("overall_class", sa.Integer(), nullable=True),
        sa.Column("reference_diameter_mm", sa.Float(), nullable=True),
        sa.Column("profile_evaluation_length_mm", sa.Float(), nullable=True),
        sa.Column("tolerance_source", sa.JSON(), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("input_hash", sa.String(length=64), nullable=False),
        sa.ForeignKeyConstraint(["cmm_report_id"], ["cmm_reports.id"],
                                name=op.f("fk_rack_quality_cmm_report_id_cmm_reports"), ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("cmm_report_id", name=op.f("pk_rack_quality")),
    )
    op.create_index(op.f("ix_rack_quality_overall_class"), "rack_quality", ["overall_class"])

    op.create_table(
        "gear_set_quality",
        sa.Column("rack_serial", sa.String(length=64), nullable=False),
        sa.Column("gear_set_serial", sa.String(length=64), nullable=True),
        sa.Column("product_id", sa.String(length=64), nullable=False),
        sa.Column("cmm_report_id", sa.Integer(), nullable=True),
        sa.Column("rack_drive_run_id", sa.Integer(), nullable=True),
        sa.Column("pinion_drive_run_id", sa.Integer(), nullable=True),
        sa.Column("station", sa.String(length=64), nullable=True),
        sa.Column("tested_on", sa.Date(), nullable=True),
        sa.Column("input_hash", sa.String(length=64), nullable=False),
        sa.ForeignKeyConstraint(["cmm_report_id"], ["cmm_reports.id"],
                                name=op.f("fk_gear_set_quality_cmm_report_id_cmm_reports")),
        sa.ForeignKeyConstraint(["gear_set_serial"], ["gear_sets.serial"],
                                name=op.f("fk_gear_set_quality_gear_set_serial_gear_sets")),
        sa.ForeignKeyConstraint(["pinion_drive_run_id"], ["bench_runs.id"],
                                name=op.f("fk_gear_set_quality_pinion_drive_run_id_bench_runs")),
        sa.ForeignKeyConstraint(["rack_drive_run_id"], ["bench_runs.id"],
                                name=op.f("fk_gear_set_quality_rack_drive_run_id_bench_runs")),
        sa.PrimaryKeyConstraint("rack_serial", name=op.f("pk_gear_set_quality")),
        sa.UniqueConstraint("gear_set_serial", name=op.f("uq_gear_set_quality_gear_set_serial")),
    )
    op.create_index(op.f("ix_gear_set_quality_cmm_report_id"), "gear_set_quality", ["cmm_report_id"])
    op.create_index(op.f("ix_gear_set_quality_product_id"), "gear_set_quality", ["product_id"])
    op.create_index(op.f("ix_gear_set_quality_station"), "gear_set_quality", ["station"])
    op.create_index(op.f("ix_gear_set_quality_tested_on"), "gear_set_quality", ["tested_on"])

    op.create_table(
        "quality_flags",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("rack_serial", sa.String(length=64), nullable=False),
        sa.Column("gear_set_serial", sa.String(length=64), nullable=True),
        sa.Column("check_name", sa.String(length=32), nullable=False),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("status", sa.String(length=8), nullable=False),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("value_lo", sa.Float(), nullable=True),
        sa.Column("value_hi", sa.Float(), nullable=True),
        sa.Column("limit_lo", sa.Float(), nullable=True),
        sa.Column("limit_hi", sa.Float(), nullable=True),
        sa.Column("unit", sa.String(length=8), nullable=False),
        sa.Column("model_version_id", sa.Integer(), nullable=True),
        sa.Column("bench_run_id", sa.Integer(), nullable=True),
        sa.Column("cmm_report_id", sa.Integer(), nullable=True),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.CheckConstraint("status IN ('pass', 'fail', 'unknown')", name=op.f("ck_quality_flags_status")),
        sa.CheckConstraint("source IN ('measured', 'predicted')", name=op.f("ck_quality_flags_source")),
        sa.ForeignKeyConstraint(["bench_run_id"], ["bench_runs.id"],
                                name=op.f("fk_quality_flags_bench_run_id_bench_runs")),
        sa.ForeignKeyConstraint(["cmm_report_id"], ["cmm_reports.id"],
                                name=op.f("fk_quality_flags_cmm_report_id_cmm_reports")),
        sa.ForeignKeyConstraint(["gear_set_serial"], ["gear_sets.serial"],
                                name=op.f("fk_quality_flags_gear_set_serial_gear_sets")),
        sa.ForeignKeyConstraint(["model_version_id"], ["model_versions.id"],
                                name=op.f("fk_quality_flags_model_version_id_model_versions")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_quality_flags")),
        sa.UniqueConstraint("rack_serial", "check_name", "source", name=op.f("uq_quality_flags_rack_serial")),
    )
    op.create_index(op.f("ix_quality_flags_gear_set_serial"), "quality_flags", ["gear_set_serial"])
    op.create_index("ix_quality_flags_check_source_status", "quality_flags", ["check_name", "source", "status"])

    for name in VIEW_ORDER:
        op.execute(f"CREATE VIEW {name} AS {VIEWS[name].strip()}")


def downgrade() -> None:
    for name in reversed(VIEW_ORDER):
        op.execute(f"DROP VIEW {name}")
    for table in ("quality_flags", "gear_set_quality", "rack_quality"):
        op.drop_table(table)
