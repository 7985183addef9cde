"""The audit trail: one append-only table, each row hash-chained to the previous one.

Rows are never updated or deleted: triggers created by the migration refuse it on
SQLite and PostgreSQL. ``hash`` covers the row's canonical JSON and ``prev_hash``, so
an edit made with the triggers bypassed is found by ``rehab audit verify``:

- ``hash_version`` 2 (every row written since migration 0008): HMAC-SHA256 with the
  server key ``REHAB_AUDIT_KEY``; whoever can drop the triggers cannot recompute it.
- ``hash_version`` 1 (rows written before): plain SHA-256, kept as written. They are
  protected by the first version-2 row, whose keyed hash covers the last of them.

The chain head is anchored outside the database (``backend.audit.anchor``), so deleting
the newest rows is found too.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Index, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from backend.db import Base, UTCDateTime, utcnow

ACTIONS = (
    "create",
    "update",
    "archive",
    "login",
    "login_failed",
    "logout",
    "export",
    "session_control",
    "permission_denied",
)


class AuditEvent(Base):
    __tablename__ = "audit_event"
    __table_args__ = (
        Index("ix_audit_event_object", "object_type", "object_id"),
        Index("ix_audit_event_action_at", "action", "at"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    seq: Mapped[int] = mapped_column(unique=True)
    at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(default=None, index=True)
    user_email: Mapped[str | None] = mapped_column(String(254), default=None)
    action: Mapped[str] = mapped_column(String(40))
    object_type: Mapped[str] = mapped_column(String(40))
    object_id: Mapped[str | None] = mapped_column(String(254), default=None)
    site_id: Mapped[int | None] = mapped_column(default=None)
    old: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    new: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    detail: Mapped[str] = mapped_column(Text, default="")
    prev_hash: Mapped[str] = mapped_column(String(64))
    hash: Mapped[str] = mapped_column(String(64))
    hash_version: Mapped[int] = mapped_column(default=2, server_default="1")
