"""login throttling and keyed audit chain (operations)

- ``login_throttle``: failed logins per (account, client address) and per client
  address, with their back-off (``backend.auth.throttle``).
- ``audit_event.hash_version``: the chain is versioned, not re-keyed. Rows written
  before this revision keep their unkeyed SHA-256 hash (version 1, the column's server
  default fills them); every row written after gets an HMAC-SHA256 with the server key
  (version 2), whose hash covers the last version-1 row, so the old rows stay
  verifiable and protected. Nothing is rewritten, so the append-only triggers stay.

Revision ID: 20261215_0008
Revises: 20261215_0007
Create Date: 2026-12-15 09:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261215_0008"
down_revision: str | None = "20261215_0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column(
        "audit_event",
        sa.Column("hash_version", sa.Integer(), server_default="1", nullable=False),
    )
    op.create_table(
        "login_throttle",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("scope", sa.String(length=20), nullable=False),
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("failures", sa.Integer(), nullable=False),
        sa.Column("last_failure_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("blocked_until", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_login_throttle")),
        sa.UniqueConstraint("scope", "key", name=op.f("uq_login_throttle_scope")),
    )
    op.create_index(
        op.f("ix_login_throttle_last_failure_at"), "login_throttle", ["last_failure_at"]
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_login_throttle_last_failure_at"), table_name="login_throttle")
    op.drop_table("login_throttle")
    # a plain ALTER TABLE (SQLite >= 3.35 and PostgreSQL): the table keeps its triggers.
    # Rows written since are keyed (version 2): the revision before cannot verify them.
    op.execute("ALTER TABLE audit_event DROP COLUMN hash_version")
