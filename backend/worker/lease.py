"""Session leases and the reaper that marks abandoned sessions ``interrupted``."""

from __future__ import annotations

import logging
import threading
from datetime import timedelta

from sqlalchemy import update
from sqlalchemy.orm import Session

from backend.db import get_sessionmaker, utcnow
from backend.sessions.models import RehabSession, SessionEvent

log = logging.getLogger(__name__)
RUNNING_STATUSES = ("running", "paused", "estopped")


def claim(*, db: Session, session_id: int, worker_id: str, lease_s: float) -> bool:
    """Atomically take a queued session for this worker."""
    now = utcnow()
    result = db.execute(
        update(RehabSession)
        .where(RehabSession.id == session_id, RehabSession.status == "queued")
        .values(
            status="running",
            worker_id=worker_id,
            lease_until=now + timedelta(seconds=lease_s),
            started_at=now,
            detail=None,
        )
    )
    db.commit()
    return bool(getattr(result, "rowcount", 0) == 1)


def renew(*, db: Session, session_id: int, worker_id: str, lease_s: float) -> bool:
    """Extend the lease; False when the session is no longer ours (reaped, stopped)."""
    result = db.execute(
        update(RehabSession)
        .where(
            RehabSession.id == session_id,
            RehabSession.worker_id == worker_id,
            RehabSession.status.in_(RUNNING_STATUSES),
        )
        .values(lease_until=utcnow() + timedelta(seconds=lease_s))
    )
    db.commit()
    return bool(getattr(result, "rowcount", 0) == 1)


def mark_interrupted(*, db: Session, session_id: int, reason: str) -> bool:
    result = db.execute(
        update(RehabSession)
        .where(RehabSession.id == session_id, RehabSession.status.in_(RUNNING_STATUSES))
        .values(
            status="interrupted",
            detail=reason,
            lease_until=None,
            viewer_address=None,
            control_address=None,
            current_trial=None,
        )
    )
    changed = bool(getattr(result, "rowcount", 0) == 1)
    if changed:
        db.add(SessionEvent(session_id=session_id, kind="interrupted", detail=reason))
    db.commit()
    return changed


def reap_expired(*, db: Session) -> list[int]:
    """Mark every running session whose lease ran out ``interrupted``."""
    ids = list(
        db.scalars(
            RehabSession.__table__.select()  # type: ignore[attr-defined]
            .with_only_columns(RehabSession.id)
            .where(
                RehabSession.status.in_(RUNNING_STATUSES),
                RehabSession.lease_until < utcnow(),
            )
        )
    )
    for sid in ids:
        if mark_interrupted(db=db, session_id=sid, reason="lease expired: worker lost"):
            log.warning("session %s interrupted: lease expired", sid)
    return ids


class Reaper(threading.Thread):
    """Background thread in the API process, checking leases every ``period_s``."""

    def __init__(self, period_s: float = 2.0) -> None:
        super().__init__(name="rehab-reaper", daemon=True)
        self.period_s = period_s
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.wait(self.period_s):
            try:
                with get_sessionmaker()() as db:
                    reap_expired(db=db)
            except Exception:  # the reaper must survive a database hiccup
                log.exception("reaper pass failed")

    def stop(self) -> None:
        self._stop_event.set()
