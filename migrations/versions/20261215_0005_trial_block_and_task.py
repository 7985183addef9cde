"""trial block and task: where a trial sits in its session's plan

Revision ID: 20261215_0005
Revises: 20261212_0004
Create Date: 2026-12-15 07:30:00

Trials stored before this revision get their block and task from the only place
they were kept, the planar_fes metrics ``unassisted_block`` (0 start, 1 end),
``task_angle_deg`` and ``task_movement_s``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261215_0005"
down_revision: str | None = "20261212_0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_MOVEMENT = {7.5: "slow", 5.0: "fast"}


def upgrade() -> None:
    with op.batch_alter_table("trial", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("block", sa.String(length=20), nullable=False, server_default="assisted")
        )
        batch_op.add_column(
            sa.Column("task", sa.String(length=80), nullable=False, server_default="")
        )
        batch_op.add_column(sa.Column("timing", sa.JSON(), nullable=True))
    conn = op.get_bind()
    trial = sa.table(
        "trial",
        sa.column("id", sa.Integer),
        sa.column("label", sa.String),
        sa.column("metrics", sa.JSON),
        sa.column("block", sa.String),
        sa.column("task", sa.String),
    )
    rows = conn.execute(sa.select(trial.c.id, trial.c.label, trial.c.metrics)).all()
    for trial_id, label, metrics in rows:
        m = json.loads(metrics) if isinstance(metrics, str) else (metrics or {})
        block = "identification" if label == "identification" else "assisted"
        if label == "unassisted":
            block = {0.0: "start", 1.0: "end"}.get(float(m.get("unassisted_block", -1.0)), block)
        task = ""
        if "task_angle_deg" in m and float(m.get("task_movement_s", 0.0)) in _MOVEMENT:
            task = f"a{int(m['task_angle_deg'])}_{_MOVEMENT[float(m['task_movement_s'])]}"
        if block != "assisted" or task:
            conn.execute(
                sa.update(trial).where(trial.c.id == trial_id).values(block=block, task=task)
            )


def downgrade() -> None:
    with op.batch_alter_table("trial", schema=None) as batch_op:
        batch_op.drop_column("timing")
        batch_op.drop_column("task")
        batch_op.drop_column("block")
