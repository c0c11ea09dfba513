"""The first schema: products, racks, CMM reports and values, gear sets, bench runs, ingest log.

Revision ID: 0001
Revises:
Create Date: 2026-12-14

Written out rather than generated at run time, so that the schema a database
gets never depends on the models of the day; later changes are new revisions.
Names are spelled out (``op.f``) as rackqc.db.models.NAMING_CONVENTION makes them.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "ingest_log",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("file_name", sa.String(length=512), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=32), nullable=True),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("stored_as", sa.String(length=1024), nullable=True),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("finished_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_ingest_log")),
        sa.UniqueConstraint("sha256", name=op.f("uq_ingest_log_sha256")),
    )
    op.create_index(op.f("ix_ingest_log_status"), "ingest_log", ["status"])

    op.create_table(
        "products",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("design", sa.JSON(), nullable=False),
        sa.Column("ingest_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["ingest_id"], ["ingest_log.id"], name=op.f("fk_products_ingest_id_ingest_log")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_products")),
    )

    op.create_table(
        "racks",
        sa.Column("serial", sa.String(length=64), nullable=False),
        sa.Column("product_id", sa.String(length=64), nullable=False),
        sa.PrimaryKeyConstraint("serial", name=op.f("pk_racks")),
    )
    op.create_index(op.f("ix_racks_product_id"), "racks", ["product_id"])

    op.create_table(
        "cmm_reports",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("rack_serial", sa.String(length=64), nullable=False),
        sa.Column("product_id", sa.String(length=64), nullable=False),
        sa.Column("measured_at", sa.DateTime(), nullable=False),
        sa.Column("batch", sa.String(length=64), nullable=True),
        sa.Column("operator", sa.String(length=64), nullable=True),
        sa.Column("machine", sa.String(length=64), nullable=True),
        sa.Column("source_file", sa.String(length=512), nullable=False),
        sa.Column("ingest_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["ingest_id"], ["ingest_log.id"], name=op.f("fk_cmm_reports_ingest_id_ingest_log")),
        sa.ForeignKeyConstraint(["rack_serial"], ["racks.serial"], name=op.f("fk_cmm_reports_rack_serial_racks")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_cmm_reports")),
        sa.UniqueConstraint("rack_serial", "measured_at", "ingest_id", name=op.f("uq_cmm_reports_rack_serial")),
    )
    op.create_index(op.f("ix_cmm_reports_ingest_id"), "cmm_reports", ["ingest_id"])
    op.create_index(op.f("ix_cmm_reports_measured_at"), "cmm_reports", ["measured_at"])
    op.create_index(op.f("ix_cmm_reports_rack_serial"), "cmm_reports", ["rack_serial"])

    op.create_table(
        "cmm_values",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("report_id", sa.Integer(), nullable=False),
        sa.Column("key", sa.String(length=32), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("space", sa.Integer(), nullable=False),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("nominal", sa.Float(), nullable=True),
        sa.Column("lower_limit", sa.Float(), nullable=True),
        sa.Column("upper_limit", sa.Float(), nullable=True),
        sa.Column("unit", sa.String(length=8), nullable=False),
        sa.Column("attribute", sa.Integer(), nullable=False),
        sa.Column("source_line", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(
            ["report_id"], ["cmm_reports.id"], name=op.f("fk_cmm_values_report_id_cmm_reports"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_cmm_values")),
        sa.UniqueConstraint("report_id", "key", name=op.f("uq_cmm_values_report_id")),
    )
    op.create_index(op.f("ix_cmm_values_kind"), "cmm_values", ["kind"])
    op.create_index(op.f("ix_cmm_values_report_id"), "cmm_values", ["report_id"])

    op.create_table(
        "gear_sets",
        sa.Column("serial", sa.String(length=64), nullable=False),
        sa.Column("rack_serial", sa.String(length=64), nullable=False),
        sa.Column("pinion_serial", sa.String(length=64), nullable=False),
        sa.Column("product_id", sa.String(length=64), nullable=False),
        sa.PrimaryKeyConstraint("serial", name=op.f("pk_gear_sets")),
        sa.UniqueConstraint("pinion_serial", name=op.f("uq_gear_sets_pinion_serial")),
        sa.UniqueConstraint("rack_serial", name=op.f("uq_gear_sets_rack_serial")),
    )
    op.create_index(op.f("ix_gear_sets_product_id"), "gear_sets", ["product_id"])

    op.create_table(
        "bench_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("gear_set_serial", sa.String(length=64), nullable=False),
        sa.Column("test", sa.String(length=16), nullable=False),
        sa.Column("station", sa.String(length=64), nullable=False),
        sa.Column("operator", sa.String(length=64), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("sample_rate_hz", sa.Float(), nullable=True),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("duration_s", sa.Float(), nullable=False),
        sa.Column("yoke_pp_um", sa.Float(), nullable=True),
        sa.Column("roll_pp_deg", sa.Float(), nullable=True),
        sa.Column("rack_force_min_N", sa.Float(), nullable=True),
        sa.Column("rack_force_max_N", sa.Float(), nullable=True),
        sa.Column("pinion_torque_min_Nm", sa.Float(), nullable=True),
        sa.Column("pinion_torque_max_Nm", sa.Float(), nullable=True),
        sa.Column("stats", sa.JSON(), nullable=False),
        sa.Column("series_path", sa.String(length=1024), nullable=False),
        sa.Column("source_file", sa.String(length=512), nullable=False),
        sa.Column("ingest_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["gear_set_serial"], ["gear_sets.serial"], name=op.f("fk_bench_runs_gear_set_serial_gear_sets")
        ),
        sa.ForeignKeyConstraint(["ingest_id"], ["ingest_log.id"], name=op.f("fk_bench_runs_ingest_id_ingest_log")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_bench_runs")),
    )
    op.create_index("ix_bench_runs_gear_set_test", "bench_runs", ["gear_set_serial", "test"])
    op.create_index(op.f("ix_bench_runs_ingest_id"), "bench_runs", ["ingest_id"])
    op.create_index(op.f("ix_bench_runs_started_at"), "bench_runs", ["started_at"])
    op.create_index(op.f("ix_bench_runs_station"), "bench_runs", ["station"])


def downgrade() -> None:
    # Referencing tables first; their indexes go with them.
    for table in ("bench_runs", "gear_sets", "cmm_values", "cmm_reports", "racks", "products", "ingest_log"):
        op.drop_table(table)
