"""Each stored diagnosis keeps the constant gain it fitted on the yoke travel and the roll.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-21

``diagnoses`` gains ``yoke_gain``, ``yoke_gain_stderr``, ``roll_gain`` and ``roll_gain_stderr``
(dimensionless: the measurement follows (1 + g) × the prediction; NULL for rows written before,
and for a channel the run does not have). One run's gain is 1-4 of its standard errors when the
baseline is 5-10 % off, below what the run can conclude; the population of a station's gear sets
shows it (docs/diagnosis.md, "Population"), and it is read from these columns without parsing any
report. No view reads them, so none is redefined; plain ADD/DROP COLUMN on SQLite and PostgreSQL.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

COLUMNS = ("yoke_gain", "yoke_gain_stderr", "roll_gain", "roll_gain_stderr")


def upgrade() -> None:
    for name in COLUMNS:
        op.add_column("diagnoses", sa.Column(name, sa.Float(), nullable=True))


def downgrade() -> None:
    for name in reversed(COLUMNS):
        op.drop_column("diagnoses", name)
