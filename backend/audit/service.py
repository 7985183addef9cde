"""Append to the audit trail (in the same transaction as the change) and verify its chain."""

from __future__ import annotations

import hashlib
import hmac
import json
import threading
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import func, select, text
from sqlalchemy.orm import Session

from backend.audit.models import ACTIONS, AuditEvent
from backend.config import get_settings
from backend.db import utcnow

GENESIS = "0" * 64
#: the hash every new row gets: HMAC-SHA256 with the server key (1: unkeyed SHA-256)
HASH_VERSION = 2
# This lock keeps two threads of one API process from reading the same chain tail.
# Across processes (the API and `rehab create-user`, or two API processes), PostgreSQL
# takes a transaction-level advisory lock and SQLite its database write lock, both before
# the tail is read, so two writers can never chain to the same row.
_LOCK = threading.Lock()
_PG_LOCK_KEY = 727_001


def chain_key(secret: str | None = None) -> bytes:
    """The chain's HMAC key, derived from ``REHAB_AUDIT_KEY`` (one use per derived key)."""
    secret = get_settings().audit_key if secret is None else secret
    return hmac.new(secret.encode(), b"rehab audit chain v2", hashlib.sha256).digest()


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


def compute_hash(row: AuditEvent, key: bytes | None = None) -> str:
    """The row's hash as its ``hash_version`` defines it (version 2 needs the key)."""
    if row.hash_version == 1:
        return hashlib.sha256(_canonical(row)).hexdigest()
    if row.hash_version != HASH_VERSION:
        raise ValueError(f"unknown audit hash_version {row.hash_version!r}")
    # the version is hashed too: turning a keyed row into an unkeyed one changes its hash
    body = b"v2:" + _canonical(row)
    return hmac.new(key if key is not None else chain_key(), body, hashlib.sha256).hexdigest()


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
            hash_version=HASH_VERSION,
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
    #: the newest anchor the chain was checked against (its seq), if any
    anchored_seq: int | None = None


def verify(*, db: Session, anchors: Path | None = None, key: bytes | None = None) -> VerifyResult:
    """Walk the chain in order; the first row whose link or hash is wrong is named.

    Rows are checked against every anchor in ``anchors`` (default: the settings' anchor
    file): the row at an anchor's seq must carry the anchored hash, and the chain must
    reach the newest anchor (rows deleted from the end are found that way). A version-1
    (unkeyed) row after a version-2 row is refused: it could have been appended by
    anyone.
    """
    from backend.audit import anchor

    key = key if key is not None else chain_key()
    path = anchors if anchors is not None else get_settings().audit_anchor_path
    try:
        marks = anchor.read(path, key=anchor.anchor_key())
    except anchor.BadAnchor as exc:
        return VerifyResult(False, 0, exc.seq, None, str(exc))
    newest = max(marks) if marks else None
    prev = GENESIS
    expected_seq = 1
    keyed = False
    n = 0
    for row in db.scalars(select(AuditEvent).order_by(AuditEvent.seq)).yield_per(1000):
        n += 1

        def bad(reason: str, row: AuditEvent = row, n: int = n) -> VerifyResult:
            return VerifyResult(False, n, row.seq, row.id, reason, newest)

        if row.seq != expected_seq:
            return bad(f"expected seq {expected_seq}")
        if row.prev_hash != prev:
            return bad("prev_hash does not match the row before")
        if row.hash_version not in (1, HASH_VERSION):
            return bad(f"unknown hash_version {row.hash_version!r}")
        if row.hash_version == 1 and keyed:
            return bad("an unkeyed (version 1) row after keyed rows")
        keyed = keyed or row.hash_version == HASH_VERSION
        if not hmac.compare_digest(compute_hash(row, key), row.hash):
            return bad("content does not match its hash (or the audit key is not this one)")
        mark = marks.get(row.seq)
        if mark is not None and mark.hash != row.hash:
            return bad(f"the row differs from the head anchored at {mark.at}")
        prev = row.hash
        expected_seq += 1
    if newest is not None and newest >= expected_seq:
        mark = marks[newest]
        return VerifyResult(
            False,
            n,
            newest,
            None,
            f"the chain ends at seq {expected_seq - 1} but seq {newest} was anchored at "
            f"{mark.at}: rows were deleted from its end",
            newest,
        )
    return VerifyResult(True, n, anchored_seq=newest)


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
