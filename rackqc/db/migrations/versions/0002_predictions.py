"""Model versions and their predictions of bench runs (the compute stage).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14

Written out like 0001; names as rackqc.db.models.NAMING_CONVENTION makes them.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "model_versions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=128), nullable=False),
        sa.Column("model", sa.String(length=32), nullable=False),
        sa.Column("effects", sa.JSON(), nullable=False),
        sa.Column("params_source", sa.Text(), nullable=False),
        sa.Column("code_version", sa.String(length=128), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_model_versions")),
        sa.UniqueConstraint("name", name=op.f("uq_model_versions_name")),
    )

    op.create_table(
        "predictions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("model_version_id", sa.Integer(), nullable=False),
        sa.Column("bench_run_id", sa.Integer(), nullable=False),
        sa.Column("gear_set_serial", sa.String(length=64), nullable=False),
        sa.Column("cmm_report_id", sa.Integer(), nullable=True),
        sa.Column("status", sa.String(length=8), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("input_hash", sa.String(length=64), nullable=False),
        sa.Column("series_path", sa.String(length=1024), nullable=True),
        sa.Column("yoke_pp_um", sa.Float(), nullable=True),
        sa.Column("roll_pp_deg", sa.Float(), nullable=True),
        sa.Column("rack_force_min_N", sa.Float(), nullable=True),
        sa.Column("rack_force_max_N", sa.Float(), nullable=True),
        sa.Column("pinion_torque_min_Nm", sa.Float(), nullable=True),
        sa.Column("pinion_torque_max_Nm", sa.Float(), nullable=True),
        sa.Column("yoke_rms_um", sa.Float(), nullable=True),
        sa.Column("roll_rms_deg", sa.Float(), nullable=True),
        sa.Column("force_rms_N", sa.Float(), nullable=True),
        sa.Column("torque_rms_Nm", sa.Float(), nullable=True),
        sa.Column("computed_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["bench_run_id"], ["bench_runs.id"], name=op.f("fk_predictions_bench_run_id_bench_runs")
        ),
        sa.ForeignKeyConstraint(
            ["cmm_report_id"], ["cmm_reports.id"], name=op.f("fk_predictions_cmm_report_id_cmm_reports")
        ),
        sa.ForeignKeyConstraint(
            ["gear_set_serial"], ["gear_sets.serial"], name=op.f("fk_predictions_gear_set_serial_gear_sets")
        ),
        sa.ForeignKeyConstraint(
            ["model_version_id"], ["model_versions.id"], name=op.f("fk_predictions_model_version_id_model_versions")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_predictions")),
        sa.UniqueConstraint("model_version_id", "bench_run_id", name=op.f("uq_predictions_model_version_id")),
    )
    op.create_index(op.f("ix_predictions_bench_run_id"), "predictions", ["bench_run_id"])
    op.create_index(op.f("ix_predictions_cmm_report_id"), "predictions", ["cmm_report_id"])
    op.create_index(op.f("ix_predictions_gear_set_serial"), "predictions", ["gear_set_serial"])
    op.create_index(op.f("ix_predictions_status"), "predictions", ["status"])


def downgrade() -> None:
    op.drop_table("predictions")
    op.drop_table("model_versions")
