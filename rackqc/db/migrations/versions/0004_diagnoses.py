"""Stored diagnoses, the effects they conclude missing, and the SQL views of effect prevalence.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-20

Tables written out like 0001; names as rackqc.db.models.NAMING_CONVENTION makes them.
The views are plain SQL that SQLite and PostgreSQL both run unchanged, as 0003's:
no date functions (the bench day is a stored column), every division by a count
of at least one. docs/queries.md shows what they answer.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

#: View name -> the diagnoses column it groups by; NULL batches and lots are one group, '(none)'.
DIMENSIONS = {"effect_prevalence_by_day": "tested_on", "effect_prevalence_by_station": "station",
              "effect_prevalence_by_batch": "batch", "effect_prevalence_by_pinion_lot": "pinion_lot"}
NULLABLE = ("batch", "pinion_lot")


def _prevalence(column: str) -> str:
    """Per baseline model version, group and effect concluded missing anywhere under that version:
    gear sets diagnosed in the group, how many of them miss the effect, and that fraction.

    Every effect the version ever concluded gets a row in every group (0 where none missed it),
    so that a group without the effect reads 0 %, not no row."""
    group = f"COALESCE(d.{column}, '(none)')" if column in NULLABLE else f"d.{column}"
    return f"""
WITH diagnosed AS (
    SELECT d.model_version_id, {group} AS {column}, COUNT(*) AS n_diagnosed
    FROM diagnoses d WHERE d.status = 'ok'
    GROUP BY d.model_version_id, {group}
),
found AS (
    SELECT d.model_version_id, {group} AS {column}, e.effect, COUNT(*) AS n_missing
    FROM diagnoses d JOIN diagnosis_effects e ON e.diagnosis_id = d.id
    WHERE d.status = 'ok'
    GROUP BY d.model_version_id, {group}, e.effect
),
effects AS (
    SELECT DISTINCT d.model_version_id, e.effect
    FROM diagnoses d JOIN diagnosis_effects e ON e.diagnosis_id = d.id
    WHERE d.status = 'ok'
)
SELECT mv.name AS model_version, g.{column}, x.effect, g.n_diagnosed,
       COALESCE(f.n_missing, 0) AS n_missing,
       CAST(COALESCE(f.n_missing, 0) AS DOUBLE PRECISION) / g.n_diagnosed AS prevalence
FROM diagnosed g
JOIN effects x ON x.model_version_id = g.model_version_id
JOIN model_versions mv ON mv.id = g.model_version_id
LEFT JOIN found f ON f.model_version_id = g.model_version_id AND f.{column} = g.{column} AND f.effect = x.effect"""


VIEWS = {
    # One row per stored diagnosis: the gear set, its baseline, where and when it was tested, how
    # many effects it misses and structures it leaves unexplained, each channel's RMS and floor.
    "diagnosis_summary": """
SELECT d.gear_set_serial, mv.name AS model_version, d.bench_run_id, d.cmm_report_id, d.station, d.tested_on,
       d.batch, d.pinion_lot, d.status, d.n_missing, d.n_unexplained,
       d.yoke_rms_um, d.yoke_floor_um, d.roll_rms_deg, d.roll_floor_deg, d.force_rms_n, d.force_floor_n
FROM diagnoses d
JOIN model_versions mv ON mv.id = d.model_version_id""",
    **{name: _prevalence(column) for name, column in DIMENSIONS.items()},
}
VIEW_ORDER = ("diagnosis_summary", *DIMENSIONS)


def upgrade() -> None:
    op.create_table(
        "diagnoses",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("gear_set_serial", sa.String(length=64), nullable=False),
        sa.Column("bench_run_id", sa.Integer(), nullable=False),
        sa.Column("model_version_id", sa.Integer(), nullable=False),
        sa.Column("prediction_id", sa.Integer(), nullable=False),
        sa.Column("cmm_report_id", sa.Integer(), nullable=True),
        sa.Column("station", sa.String(length=64), nullable=False),
        sa.Column("tested_on", sa.Date(), nullable=False),
        sa.Column("batch", sa.String(length=64), nullable=True),
        sa.Column("pinion_lot", sa.String(length=64), nullable=True),
        sa.Column("status", sa.String(length=8), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("yoke_rms_um", sa.Float(), nullable=True),
        sa.Column("yoke_floor_um", sa.Float(), nullable=True),
        sa.Column("roll_rms_deg", sa.Float(), nullable=True),
        sa.Column("roll_floor_deg", sa.Float(), nullable=True),
        sa.Column("force_rms_n", sa.Float(), nullable=True),
        sa.Column("force_floor_n", sa.Float(), nullable=True),
        sa.Column("n_missing", sa.Integer(), nullable=False),
        sa.Column("n_unexplained", sa.Integer(), nullable=False),
        sa.Column("unexplained", sa.JSON(), nullable=False),
        sa.Column("report", sa.JSON(), nullable=True),
        sa.Column("input_hash", sa.String(length=64), nullable=False),
        sa.Column("computed_at", sa.DateTime(), nullable=False),
        sa.CheckConstraint("status IN ('ok', 'error')", name=op.f("ck_diagnoses_status")),
        sa.ForeignKeyConstraint(["bench_run_id"], ["bench_runs.id"], name=op.f("fk_diagnoses_bench_run_id_bench_runs")),
        sa.ForeignKeyConstraint(["cmm_report_id"], ["cmm_reports.id"],
                                name=op.f("fk_diagnoses_cmm_report_id_cmm_reports")),
        sa.ForeignKeyConstraint(["gear_set_serial"], ["gear_sets.serial"],
                                name=op.f("fk_diagnoses_gear_set_serial_gear_sets")),
        sa.ForeignKeyConstraint(["model_version_id"], ["model_versions.id"],
                                name=op.f("fk_diagnoses_model_version_id_model_versions")),
        sa.ForeignKeyConstraint(["prediction_id"], ["predictions.id"],
                                name=op.f("fk_diagnoses_prediction_id_predictions")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_diagnoses")),
        sa.UniqueConstraint("gear_set_serial", "model_version_id", name=op.f("uq_diagnoses_gear_set_serial")),
    )
    op.create_index(op.f("ix_diagnoses_bench_run_id"), "diagnoses", ["bench_run_id"])
    op.create_index(op.f("ix_diagnoses_gear_set_serial"), "diagnoses", ["gear_set_serial"])
    op.create_index(op.f("ix_diagnoses_station"), "diagnoses", ["station"])
    op.create_index(op.f("ix_diagnoses_tested_on"), "diagnoses", ["tested_on"])

    op.create_table(
        "diagnosis_effects",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("diagnosis_id", sa.Integer(), nullable=False),
        sa.Column("effect", sa.String(length=64), nullable=False),
        sa.Column("channels", sa.String(length=64), nullable=False),
        sa.Column("explained_fraction", sa.Float(), nullable=True),
        sa.Column("delta_bic", sa.Float(), nullable=True),
        sa.Column("params", sa.JSON(), nullable=False),
        sa.Column("units", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(["diagnosis_id"], ["diagnoses.id"],
                                name=op.f("fk_diagnosis_effects_diagnosis_id_diagnoses"), ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_diagnosis_effects")),
        sa.UniqueConstraint("diagnosis_id", "effect", name=op.f("uq_diagnosis_effects_diagnosis_id")),
    )
    op.create_index(op.f("ix_diagnosis_effects_diagnosis_id"), "diagnosis_effects", ["diagnosis_id"])
    op.create_index(op.f("ix_diagnosis_effects_effect"), "diagnosis_effects", ["effect"])

    for name in VIEW_ORDER:
        op.execute(f"CREATE VIEW {name} AS {VIEWS[name].strip()}")


def downgrade() -> None:
    for name in reversed(VIEW_ORDER):
        op.execute(f"DROP VIEW {name}")
    for table in ("diagnosis_effects", "diagnoses"):
        op.drop_table(table)
