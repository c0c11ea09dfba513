"""The pinion lot of a gear set, from its bench logs, and the prevalence views that group by it.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-20

``gear_sets`` gains ``pinion_lot`` (NULL: no bench file of the gear set names one;
docs/formats.md, "Bench logs"). The diagnosis stage writes ``diagnoses.pinion_lot``
as NULL, so ``diagnosis_summary`` and ``effect_prevalence_by_pinion_lot`` take the
diagnosis's lot if it has one, else its gear set's: the same plain SQL on SQLite and
PostgreSQL as 0004's views, and 0004's definitions come back on downgrade.
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib import import_module

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_0004 = import_module("rackqc.db.migrations.versions.0004_diagnoses")
#: The views this revision redefines, in 0004's order (the summary first).
REDEFINED = ("diagnosis_summary", "effect_prevalence_by_pinion_lot")
#: A diagnosis's pinion lot: its own, else its gear set's (``gs``, joined on the serial).
LOT = "COALESCE(d.pinion_lot, gs.pinion_lot)"
_JOIN = "FROM diagnoses d JOIN gear_sets gs ON gs.serial = d.gear_set_serial"


def _with_lot(sql: str) -> str:
    """0004's view with every ``d.pinion_lot`` read through the gear set: the FROM clauses join it."""
    named = sql.replace("d.batch, d.pinion_lot,", "d.batch, d.pinion_lot AS pinion_lot,")   # the summary's column
    return named.replace("d.pinion_lot", LOT).replace("FROM diagnoses d", _JOIN)


VIEWS = {name: _with_lot(_0004.VIEWS[name]) for name in REDEFINED}


def upgrade() -> None:
    with op.batch_alter_table("gear_sets") as batch:
        batch.add_column(sa.Column("pinion_lot", sa.String(length=64), nullable=True))
    _replace_views(VIEWS)


def downgrade() -> None:
    _replace_views(_0004.VIEWS)
    with op.batch_alter_table("gear_sets") as batch:
        batch.drop_column("pinion_lot")


def _replace_views(views: dict[str, str]) -> None:
    for name in reversed(REDEFINED):
        op.execute(f"DROP VIEW {name}")
    for name in REDEFINED:
        op.execute(f"CREATE VIEW {name} AS {views[name].strip()}")
