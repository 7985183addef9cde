"""sites roles patients assessments audit

Every user and patient gets a site (existing rows go to the ``default`` site created
here); patients get demographics, anthropometrics and their stimulation limit; FMA-UE
and ARAT are stored at item level with versions; the audit trail is append-only,
enforced by triggers written by hand below (SQLite and PostgreSQL).

Revision ID: 20261212_0003
Revises: 20261212_0002
Create Date: 2026-12-12 04:42:53.937069
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

SQLITE_TRIGGERS = [
    """CREATE TRIGGER audit_event_no_update BEFORE UPDATE ON audit_event
    BEGIN SELECT RAISE(ABORT, 'audit_event is append-only: UPDATE refused'); END""",
    """CREATE TRIGGER audit_event_no_delete BEFORE DELETE ON audit_event
    BEGIN SELECT RAISE(ABORT, 'audit_event is append-only: DELETE refused'); END""",
]
PG_TRIGGERS = [
    """CREATE FUNCTION audit_event_append_only() RETURNS trigger LANGUAGE plpgsql AS $$
    BEGIN RAISE EXCEPTION 'audit_event is append-only: % refused', TG_OP; END $$""",
    """CREATE TRIGGER audit_event_no_change BEFORE UPDATE OR DELETE ON audit_event
    FOR EACH ROW EXECUTE FUNCTION audit_event_append_only()""",
    """CREATE TRIGGER audit_event_no_truncate BEFORE TRUNCATE ON audit_event
    FOR EACH STATEMENT EXECUTE FUNCTION audit_event_append_only()""",
]
SQLITE_DROP = [
    "DROP TRIGGER IF EXISTS audit_event_no_update",
    "DROP TRIGGER IF EXISTS audit_event_no_delete",
]
PG_DROP = [
    "DROP TRIGGER IF EXISTS audit_event_no_truncate ON audit_event",
    "DROP TRIGGER IF EXISTS audit_event_no_change ON audit_event",
    "DROP FUNCTION IF EXISTS audit_event_append_only()",
]


revision: str = "20261212_0003"
down_revision: str | None = "20261212_0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "audit_event",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=True),
        sa.Column("user_email", sa.String(length=254), nullable=True),
        sa.Column("action", sa.String(length=40), nullable=False),
        sa.Column("object_type", sa.String(length=40), nullable=False),
        sa.Column("object_id", sa.String(length=254), nullable=True),
        sa.Column("site_id", sa.Integer(), nullable=True),
        sa.Column("old", sa.JSON(), nullable=True),
        sa.Column("new", sa.JSON(), nullable=True),
        sa.Column("detail", sa.Text(), nullable=False),
        sa.Column("prev_hash", sa.String(length=64), nullable=False),
        sa.Column("hash", sa.String(length=64), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_audit_event")),
        sa.UniqueConstraint("seq", name=op.f("uq_audit_event_seq")),
    )
    with op.batch_alter_table("audit_event", schema=None) as batch_op:
        batch_op.create_index("ix_audit_event_action_at", ["action", "at"], unique=False)
        batch_op.create_index(batch_op.f("ix_audit_event_at"), ["at"], unique=False)
        batch_op.create_index("ix_audit_event_object", ["object_type", "object_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_audit_event_user_id"), ["user_id"], unique=False)
    for statement in PG_TRIGGERS if op.get_bind().dialect.name == "postgresql" else SQLITE_TRIGGERS:
        op.execute(statement)

    op.create_table(
        "site",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("code", sa.String(length=40), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_site")),
        sa.UniqueConstraint("code", name=op.f("uq_site_code")),
    )
    op.execute(
        sa.text(
            "INSERT INTO site (code, name, created_at) VALUES ('default', 'Default site', :now)"
        ).bindparams(now=datetime.now(UTC))
    )
    default_site = "(SELECT id FROM site WHERE code = 'default')"
    op.create_table(
        "site_grant",
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.Column("site_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["site_id"], ["site.id"], name=op.f("fk_site_grant_site_id_site"), ondelete="CASCADE"
        ),
        sa.ForeignKeyConstraint(
            ["user_id"],
            ["user_account.id"],
            name=op.f("fk_site_grant_user_id_user_account"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("user_id", "site_id", name=op.f("pk_site_grant")),
    )
    op.create_table(
        "assessment",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("instrument", sa.String(length=10), nullable=False),
        sa.Column("current_version", sa.Integer(), nullable=False),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "instrument IN ('fmaue', 'arat')", name=op.f("ck_assessment_instrument")
        ),
        sa.ForeignKeyConstraint(
            ["created_by_id"],
            ["user_account.id"],
            name=op.f("fk_assessment_created_by_id_user_account"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["patient_id"],
            ["patient.id"],
            name=op.f("fk_assessment_patient_id_patient"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_assessment")),
    )
    with op.batch_alter_table("assessment", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_assessment_patient_id"), ["patient_id"], unique=False)

    op.create_table(
        "assessment_version",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("assessment_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("assessed_on", sa.Date(), nullable=False),
        sa.Column("assessor", sa.String(length=120), nullable=False),
        sa.Column("phase", sa.String(length=20), nullable=False),
        sa.Column("arm", sa.String(length=5), nullable=False),
        sa.Column("items", sa.JSON(), nullable=False),
        sa.Column("implied_items", sa.JSON(), nullable=False),
        sa.Column("subtotals", sa.JSON(), nullable=False),
        sa.Column("total", sa.Integer(), nullable=False),
        sa.Column("notes", sa.Text(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("changed_by_id", sa.Integer(), nullable=True),
        sa.Column("changed_by_email", sa.String(length=254), nullable=True),
        sa.Column("changed_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint("arm IN ('left', 'right')", name=op.f("ck_assessment_version_arm")),
        sa.CheckConstraint(
            "phase IN ('baseline', 'interim', 'discharge', 'follow_up')",
            name=op.f("ck_assessment_version_phase"),
        ),
        sa.ForeignKeyConstraint(
            ["assessment_id"],
            ["assessment.id"],
            name=op.f("fk_assessment_version_assessment_id_assessment"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["changed_by_id"],
            ["user_account.id"],
            name=op.f("fk_assessment_version_changed_by_id_user_account"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_assessment_version")),
        sa.UniqueConstraint("assessment_id", "version", name="assessment_version_number"),
    )
    with op.batch_alter_table("assessment_version", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_assessment_version_assessment_id"), ["assessment_id"], unique=False
        )

    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.add_column(sa.Column("site_id", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("sex", sa.String(length=10), nullable=True))
        batch_op.add_column(sa.Column("dominant_side", sa.String(length=5), nullable=True))
        batch_op.add_column(sa.Column("stroke_type", sa.String(length=20), nullable=True))
        batch_op.add_column(sa.Column("height_m", sa.Double(), nullable=True))
        batch_op.add_column(sa.Column("mass_kg", sa.Double(), nullable=True))
        batch_op.add_column(
            sa.Column("hand_length_m", sa.Double(), server_default="0.18", nullable=False)
        )
        batch_op.add_column(
            sa.Column("upper_arm_estimated", sa.Boolean(), server_default="0", nullable=False)
        )
        batch_op.add_column(
            sa.Column("forearm_estimated", sa.Boolean(), server_default="0", nullable=False)
        )
        batch_op.add_column(
            sa.Column("hand_estimated", sa.Boolean(), server_default="1", nullable=False)
        )
        batch_op.add_column(
            sa.Column("max_pulse_width_us", sa.Integer(), server_default="300", nullable=False)
        )
        batch_op.add_column(sa.Column("notes", sa.Text(), server_default="", nullable=False))
        batch_op.add_column(sa.Column("archived_at", sa.DateTime(timezone=True), nullable=True))
    op.execute(f"UPDATE patient SET site_id = {default_site}")
    op.execute("UPDATE patient SET hand_length_m = 0.108 / 0.186 * upper_arm_length_m")
    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.alter_column("site_id", existing_type=sa.Integer(), nullable=False)
        batch_op.create_check_constraint(
            op.f("ck_patient_hand"), "hand_length_m > 0 AND hand_length_m < 1"
        )
        batch_op.create_check_constraint(
            op.f("ck_patient_max_pulse_width"),
            "max_pulse_width_us > 0 AND max_pulse_width_us <= 300",
        )
        batch_op.drop_constraint(batch_op.f("uq_patient_code"), type_="unique")
        batch_op.create_index(batch_op.f("ix_patient_site_id"), ["site_id"], unique=False)
        batch_op.create_unique_constraint("site_code", ["site_id", "code"])
        batch_op.create_foreign_key(
            batch_op.f("fk_patient_site_id_site"), "site", ["site_id"], ["id"], ondelete="RESTRICT"
        )

    with op.batch_alter_table("user_account", schema=None) as batch_op:
        batch_op.add_column(sa.Column("site_id", sa.Integer(), nullable=True))
    op.execute(f"UPDATE user_account SET site_id = {default_site}")
    with op.batch_alter_table("user_account", schema=None) as batch_op:
        batch_op.alter_column("site_id", existing_type=sa.Integer(), nullable=False)
        batch_op.create_index(batch_op.f("ix_user_account_site_id"), ["site_id"], unique=False)
        batch_op.create_foreign_key(
            batch_op.f("fk_user_account_site_id_site"),
            "site",
            ["site_id"],
            ["id"],
            ondelete="RESTRICT",
        )


def downgrade() -> None:
    with op.batch_alter_table("user_account", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("fk_user_account_site_id_site"), type_="foreignkey")
        batch_op.drop_index(batch_op.f("ix_user_account_site_id"))
        batch_op.drop_column("site_id")

    with op.batch_alter_table("patient", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("fk_patient_site_id_site"), type_="foreignkey")
        batch_op.drop_constraint("site_code", type_="unique")
        batch_op.drop_constraint(op.f("ck_patient_max_pulse_width"), type_="check")
        batch_op.drop_constraint(op.f("ck_patient_hand"), type_="check")
        batch_op.drop_index(batch_op.f("ix_patient_site_id"))
        batch_op.create_unique_constraint(batch_op.f("uq_patient_code"), ["code"])
        batch_op.drop_column("archived_at")
        batch_op.drop_column("notes")
        batch_op.drop_column("max_pulse_width_us")
        batch_op.drop_column("hand_estimated")
        batch_op.drop_column("forearm_estimated")
        batch_op.drop_column("upper_arm_estimated")
        batch_op.drop_column("hand_length_m")
        batch_op.drop_column("mass_kg")
        batch_op.drop_column("height_m")
        batch_op.drop_column("stroke_type")
        batch_op.drop_column("dominant_side")
        batch_op.drop_column("sex")
        batch_op.drop_column("site_id")

    with op.batch_alter_table("assessment_version", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_assessment_version_assessment_id"))

    op.drop_table("assessment_version")
    with op.batch_alter_table("assessment", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_assessment_patient_id"))

    op.drop_table("assessment")
    op.drop_table("site_grant")
    op.drop_table("site")
    for statement in PG_DROP if op.get_bind().dialect.name == "postgresql" else SQLITE_DROP:
        op.execute(statement)
    with op.batch_alter_table("audit_event", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_audit_event_user_id"))
        batch_op.drop_index("ix_audit_event_object")
        batch_op.drop_index(batch_op.f("ix_audit_event_at"))
        batch_op.drop_index("ix_audit_event_action_at")

    op.drop_table("audit_event")
