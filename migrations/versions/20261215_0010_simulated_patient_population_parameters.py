"""simulated patient population parameters (virtual patients)

``patient.population_preset``, ``population_seed``, ``population_overrides``: the
virtual patient of a simulated patient (``sim.population.draw(preset, seed,
overrides)``), so the patient, not the protocol, carries the plant a station
builds. NULL preset for a real patient. Existing rows stay NULL (nothing is
drawn for them).

Revision ID: 20261215_0010
Revises: 20261215_0009
Create Date: 2026-12-15 09:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261215_0010"
down_revision: str | None = "20261215_0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.add_column(sa.Column("population_preset", sa.String(length=30), nullable=True))
        batch_op.add_column(sa.Column("population_seed", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("population_overrides", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.drop_column("population_overrides")
        batch_op.drop_column("population_seed")
        batch_op.drop_column("population_preset")
