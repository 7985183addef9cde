"""Append to the audit trail (in the same transaction as the change) and verify its chain."""

from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import func, select, text
from sqlalchemy.orm import Session

from backend.audit.models import ACTIONS, AuditEvent
from backend.db import utcnow

GENESIS = "0" * 64
# This lock keeps two threads of one API process from reading the same chain tail.
# Across processes (the API and `rehab create-user`, or two API processes), PostgreSQL
# takes a transaction-level advisory lock and SQLite its database write lock, both before
# the tail is read, so two writers can never chain to the same row.
_LOCK = threading.Lock()
_PG_LOCK_KEY = 727_001


def _canonical(row: AuditEvent) -> bytes:
    at = row.at.astimezone(UTC) if row.at.tzinfo else row.at.replace(tzinfo=UTC)
    body = {
        "seq": row.seq,
        "at": at.isoformat(timespec="microseconds"),
        "user_id": row.user_id,
        "user_email": row.user_email,
        "action": row.action,
        "object_type": row.object_type,
        "object_id": row.object_id,
        "site_id": row.site_id,
        "old": row.old,
        "new": row.new,
        "detail": row.detail,
        "prev_hash": row.prev_hash,
    }
    return json.dumps(body, sort_keys=True, separators=(",", ":"), default=str).encode()


def compute_hash(row: AuditEvent) -> str:
    return hashlib.sha256(_canonical(row)).hexdigest()


def _jsonable(values: dict[str, Any] | None) -> dict[str, Any] | None:
    if values is None:
        return None
    return dict(json.loads(json.dumps(values, default=str)))


def commit_with(
    *,
    db: Session,
    action: str,
    object_type: str,
    object_id: object = None,
    user: Any = None,
    user_email: str | None = None,
    site_id: int | None = None,
    old: dict[str, Any] | None = None,
    new: dict[str, Any] | None = None,
    detail: str = "",
) -> AuditEvent:
    """Add one audit row chained to the last one and commit it with the pending change."""
    if action not in ACTIONS:
        raise ValueError(f"unknown audit action {action!r}")
    with _LOCK:
        dialect = db.get_bind().dialect.name
        if dialect == "postgresql":
            db.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_LOCK_KEY})
        elif dialect == "sqlite":
            # a write statement (matching no row, so the append-only trigger never
            # fires) opens the write transaction: other writers wait for our commit
            db.execute(text("UPDATE audit_event SET seq = seq WHERE 0"))
        last = db.scalars(select(AuditEvent).order_by(AuditEvent.seq.desc()).limit(1)).first()
        row = AuditEvent(
            seq=(last.seq + 1) if last else 1,
            at=utcnow(),
            user_id=getattr(user, "id", None),
            user_email=user_email if user_email is not None else getattr(user, "email", None),
            action=action,
            object_type=object_type,
            object_id=None if object_id is None else str(object_id),
            site_id=site_id,
            old=_jsonable(old),
            new=_jsonable(new),
            detail=detail,
            prev_hash=last.hash if last else GENESIS,
        )
        row.hash = compute_hash(row)
        db.add(row)
        db.commit()
    return row


def diff(old: dict[str, Any], new: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Only the fields that changed, as (old values, new values)."""
    keys = [k for k in new if old.get(k) != new.get(k)]
    return {k: old.get(k) for k in keys}, {k: new[k] for k in keys}


@dataclass(frozen=True)
class VerifyResult:
    ok: bool
    rows: int
    bad_seq: int | None = None
    bad_id: int | None = None
    reason: str = ""


def verify(*, db: Session) -> VerifyResult:
    """Walk the chain in order; the first row whose link or hash is wrong is named."""
    prev = GENESIS
    expected_seq = 1
    n = 0
    for row in db.scalars(select(AuditEvent).order_by(AuditEvent.seq)).yield_per(1000):
        n += 1
        if row.seq != expected_seq:
            return VerifyResult(False, n, row.seq, row.id, f"expected seq {expected_seq}")
        if row.prev_hash != prev:
            return VerifyResult(
                False, n, row.seq, row.id, "prev_hash does not match the row before"
            )
        if compute_hash(row) != row.hash:
            return VerifyResult(False, n, row.seq, row.id, "content does not match its hash")
        prev = row.hash
        expected_seq += 1
    return VerifyResult(True, n)


def list_(
    *,
    db: Session,
    user_id: int | None,
    action: str | None,
    object_type: str | None,
    object_id: str | None,
    since: datetime | None,
    until: datetime | None,
    limit: int,
    offset: int,
) -> tuple[list[AuditEvent], int]:
    since = since.replace(tzinfo=UTC) if since and since.tzinfo is None else since
    until = until.replace(tzinfo=UTC) if until and until.tzinfo is None else until
    stmt = select(AuditEvent)
    if user_id is not None:
        stmt = stmt.where(AuditEvent.user_id == user_id)
    if action is not None:
        stmt = stmt.where(AuditEvent.action == action)
    if object_type is not None:
        stmt = stmt.where(AuditEvent.object_type == object_type)
    if object_id is not None:
        stmt = stmt.where(AuditEvent.object_id == object_id)
    if since is not None:
        stmt = stmt.where(AuditEvent.at >= since)
    if until is not None:
        stmt = stmt.where(AuditEvent.at < until)
    count = db.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = db.scalars(stmt.order_by(AuditEvent.seq.desc()).limit(limit).offset(offset)).all()
    return list(rows), count


def recent_failures(*, db: Session, email: str, since: datetime) -> list[datetime]:
    return list(
        db.scalars(
            select(AuditEvent.at)
            .where(
                AuditEvent.action == "login_failed",
                AuditEvent.object_type == "login",
                AuditEvent.object_id == email,
                AuditEvent.at >= since,
            )
            .order_by(AuditEvent.at)
        )
    )
