"""Session leases and the reaper that marks abandoned sessions ``interrupted``."""

from __future__ import annotations

import logging
import threading
import time
from datetime import timedelta

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from backend.db import get_sessionmaker, utcnow
from backend.metrics import count_lease
from backend.sessions import lifecycle
from backend.sessions.models import RehabSession

log = logging.getLogger(__name__)


def claim(*, db: Session, session_id: int, worker_id: str, lease_s: float) -> bool:
    """Atomically take a queued session for this worker."""
    now = utcnow()
    return lifecycle.transition(
        db=db,
        session_id=session_id,
        event="claim",
        values={
            "worker_id": worker_id,
            "lease_until": now + timedelta(seconds=lease_s),
            "started_at": now,
            "detail": None,
        },
    )


def renew(*, db: Session, session_id: int, worker_id: str, lease_s: float) -> bool:
    """Extend the lease; False when the session is no longer ours (reaped, stopped)."""
    result = db.execute(
        update(RehabSession)
        .where(
            RehabSession.id == session_id,
            RehabSession.worker_id == worker_id,
            RehabSession.status.in_(lifecycle.LIVE_STATUSES),
        )
        .values(lease_until=utcnow() + timedelta(seconds=lease_s))
    )
    db.commit()
    return bool(getattr(result, "rowcount", 0) == 1)


def mark_interrupted(*, db: Session, session_id: int, reason: str, note: str | None = None) -> bool:
    return lifecycle.transition(
        db=db,
        session_id=session_id,
        event="interrupt",
        values={
            "detail": reason,
            "lease_until": None,
            "viewer_address": None,
            "control_address": None,
            "current_trial": None,
        },
        note=note or reason,
        event_kind="interrupted",
    )


def reap_expired(*, db: Session) -> list[int]:
    """Mark every running session whose lease ran out ``interrupted``."""
    rows = db.execute(
        select(RehabSession.id, RehabSession.worker_id).where(
            RehabSession.status.in_(lifecycle.LIVE_STATUSES),
            RehabSession.lease_until < utcnow(),
        )
    ).all()
    for sid, worker in rows:
        # all the reaper knows is that the lease was not renewed in time: its process
        # stopped itself by rule 1 (database or worker gone), or died with its machine
        note = f"lease lost: not renewed in time by worker {worker}"
        if mark_interrupted(db=db, session_id=sid, reason="lease lost", note=note):
            log.warning("session %s interrupted: %s", sid, note)
            count_lease("expired")
    return [int(r[0]) for r in rows]


#: a queued session the queue does not hold is enqueued again after this long, s
REQUEUE_AFTER_S = 15.0


def queued_sessions(*, db: Session) -> list[int]:
    return list(db.scalars(select(RehabSession.id).where(RehabSession.status == "queued")))


def pending_in_queue() -> set[int]:
    """Sessions the queue holds now (waiting for a worker, or scheduled to be retried)."""
    from backend.worker import tasks  # noqa: F401  (the task must be known to read it)
    from backend.worker.queue import huey

    # a task waiting in the schedule (a study session retried when its worker's study
    # slots were full) is not lost either
    return {int(t.args[0]) for t in [*huey.pending(), *huey.scheduled()] if t.args}


class Reaper(threading.Thread):
    """Background thread in the API process, every ``period_s``: sessions whose lease ran
    out become ``interrupted``, and sessions ``queued`` in the database that the queue
    lost (Huey delivers at most once; a Redis without persistence forgets on restart)
    are enqueued again. The database is the source of truth."""

    def __init__(self, period_s: float = 2.0) -> None:
        super().__init__(name="rehab-reaper", daemon=True)
        self.period_s = period_s
        self._stop_event = threading.Event()
        self._first_missing: dict[int, float] = {}  # session -> when it was first missed

    def run(self) -> None:
        while not self._stop_event.wait(self.period_s):
            try:
                with get_sessionmaker()() as db:
                    reap_expired(db=db)
                    from backend.studies import service as studies

                    studies.reap(db=db)  # interrupted study sessions back, chains extended
                    queued = queued_sessions(db=db)
                if queued:
                    self.requeue_lost(queued, pending_in_queue(), time.monotonic())
            except Exception:  # the reaper must survive a database or queue hiccup
                log.exception("reaper pass failed")

    def requeue_lost(self, queued: list[int], pending: set[int], now: float) -> list[int]:
        """Enqueue again what is queued but not in the queue for ``REQUEUE_AFTER_S``."""
        from backend.worker.tasks import enqueue_session

        missing = [s for s in queued if s not in pending]
        self._first_missing = {s: self._first_missing.get(s, now) for s in missing}
        again = [s for s, t in self._first_missing.items() if now - t >= REQUEUE_AFTER_S]
        for sid in again:
            log.warning("session %s is queued but not in the queue: enqueued again", sid)
            enqueue_session(sid)
            self._first_missing[sid] = now
        return again

    def stop(self) -> None:
        self._stop_event.set()
