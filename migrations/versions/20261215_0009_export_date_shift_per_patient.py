"""export date shift per patient (interoperability)

``patient.export_date_shift_days``: the random whole-day offset a pseudonymised export
adds to every date of the patient (drawn once, on the first such export, then kept so
two exports of the same patient line up). NULL until then.

Revision ID: 20261215_0009
Revises: 20261215_0008
Create Date: 2026-12-15 09:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261215_0009"
down_revision: str | None = "20261215_0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.add_column(sa.Column("export_date_shift_days", sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.drop_column("export_date_shift_days")
