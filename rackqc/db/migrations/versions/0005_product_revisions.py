"""Product revisions: a product file with a known id is a new stored version, never an overwrite.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-20

``products`` keeps the current design and gains its ``revision`` number;
``product_revisions`` keeps every design a product ever had, with the ingest-log
row of the file that brought it. Existing products become revision 1. The
ingest log gains ``warnings``: what a file's reader or the store doubted without
refusing the file (an unknown characteristic, a product revised, a duplicate
measurement), one line each. Named so that another ``0004`` can be renumbered
around it when branches merge.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "product_revisions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("product_id", sa.String(length=64), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("design", sa.JSON(), nullable=False),
        sa.Column("ingest_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["ingest_id"], ["ingest_log.id"], name=op.f("fk_product_revisions_ingest_id_ingest_log")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_product_revisions")),
        sa.UniqueConstraint("product_id", "revision", name=op.f("uq_product_revisions_product_id")),
    )
    with op.batch_alter_table("products") as batch:
        batch.add_column(sa.Column("revision", sa.Integer(), nullable=False, server_default="1"))
    with op.batch_alter_table("ingest_log") as batch:
        batch.add_column(sa.Column("warnings", sa.Text(), nullable=True))
    op.execute("INSERT INTO product_revisions (product_id, revision, design, ingest_id) "
               "SELECT id, 1, design, ingest_id FROM products")


def downgrade() -> None:
    with op.batch_alter_table("ingest_log") as batch:
        batch.drop_column("warnings")
    with op.batch_alter_table("products") as batch:
        batch.drop_column("revision")
    op.drop_table("product_revisions")
