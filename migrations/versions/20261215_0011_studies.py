"""in-silico studies

``study`` (population, arms, sessions per patient, outcomes, status),
``study_patient`` (the stored randomisation to arms) and ``study_session`` (the k-th
session of each study patient; unique per study, patient and number), and
``patient.study_id``: the study a simulated patient belongs to (NULL for every other
patient, existing rows included).

Revision ID: 20261215_0011
Revises: 20261215_0010
Create Date: 2026-12-15 10:45:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261215_0011"
down_revision: str | None = "20261215_0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "study",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=120), nullable=False),
        sa.Column("site_id", sa.Integer(), nullable=False),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("population_preset", sa.String(length=30), nullable=False),
        sa.Column("population_overrides", sa.JSON(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("n_patients", sa.Integer(), nullable=False),
        sa.Column("arms", sa.JSON(), nullable=False),
        sa.Column("sessions_per_patient", sa.Integer(), nullable=False),
        sa.Column("outcomes", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["site_id"], ["site.id"], ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["created_by_id"], ["user_account.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_study_site_id", "study", ["site_id"])
    op.create_table(
        "study_patient",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("arm", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["study_id"], ["study.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["patient_id"], ["patient.id"], ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("patient_id", name="uq_study_patient_patient_id"),
        sa.UniqueConstraint("study_id", "number", name="study_patient_number"),
    )
    op.create_index("ix_study_patient_study_id", "study_patient", ["study_id"])
    op.create_table(
        "study_session",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["study_id"], ["study.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["patient_id"], ["patient.id"], ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["session_id"], ["rehab_session.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("session_id", name="uq_study_session_session_id"),
        sa.UniqueConstraint("study_id", "patient_id", "number", name="study_session_number"),
    )
    op.create_index("ix_study_session_study_id", "study_session", ["study_id"])
    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.add_column(sa.Column("study_id", sa.Integer(), nullable=True))
        batch_op.create_index("ix_patient_study_id", ["study_id"])
        batch_op.create_foreign_key(
            "fk_patient_study_id_study", "study", ["study_id"], ["id"], ondelete="RESTRICT"
        )


def downgrade() -> None:
    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.drop_constraint("fk_patient_study_id_study", type_="foreignkey")
        batch_op.drop_index("ix_patient_study_id")
        batch_op.drop_column("study_id")
    op.drop_index("ix_study_session_study_id", table_name="study_session")
    op.drop_table("study_session")
    op.drop_index("ix_study_patient_study_id", table_name="study_patient")
    op.drop_table("study_patient")
    op.drop_index("ix_study_site_id", table_name="study")
    op.drop_table("study")
