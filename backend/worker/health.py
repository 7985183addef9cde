"""Worker heartbeats and the readiness of the whole deployment.

Each worker records a heartbeat every :data:`HEARTBEAT_S` (``worker_heartbeat``);
readiness (``GET /api/ready``) asks the database, the queue, Redis when scaled out,
and whether a worker was heard from within :data:`HEARTBEAT_STALE_S`.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from datetime import timedelta
from typing import Any

from sqlalchemy import func, select, text, update
from sqlalchemy.orm import Session

from backend.config import Settings
from backend.db import get_sessionmaker, utcnow
from backend.worker.models import WorkerHeartbeat

log = logging.getLogger(__name__)

HEARTBEAT_S = 2.0
HEARTBEAT_STALE_S = 10.0


def beat(*, db: Session, worker_id: str, sessions: int) -> None:
    """Record that ``worker_id`` is alive now, with how many sessions it runs."""
    now = utcnow()
    result = db.execute(
        update(WorkerHeartbeat)
        .where(WorkerHeartbeat.worker_id == worker_id)
        .values(seen_at=now, sessions=sessions)
    )
    if getattr(result, "rowcount", 0) != 1:
        db.add(
            WorkerHeartbeat(
                worker_id=worker_id,
                host=socket.gethostname(),
                pid=os.getpid(),
                sessions=sessions,
                seen_at=now,
            )
        )
    db.commit()


class Heartbeat(threading.Thread):
    """The worker's heartbeat thread (a database hiccup is logged, never fatal)."""

    def __init__(self, worker_id: str) -> None:
        super().__init__(name="heartbeat", daemon=True)
        self.worker_id = worker_id
        self._stop_event = threading.Event()

    def run(self) -> None:
        from backend.worker.supervisor import running_sessions

        while True:
            try:
                with get_sessionmaker()() as db:
                    beat(db=db, worker_id=self.worker_id, sessions=running_sessions())
            except Exception as exc:
                log.warning("heartbeat not recorded: %s", exc)
            if self._stop_event.wait(HEARTBEAT_S):
                return

    def stop(self) -> None:
        self._stop_event.set()


def readiness(settings: Settings) -> dict[str, dict[str, Any]]:
    """Each part the deployment needs: ``{"ok": bool, "detail": str}``."""
    checks: dict[str, dict[str, Any]] = {}
    try:
        with get_sessionmaker()() as db:
            db.execute(text("SELECT 1"))
            fresh = utcnow() - timedelta(seconds=HEARTBEAT_STALE_S)
            workers = db.scalar(
                select(func.count())
                .select_from(WorkerHeartbeat)
                .where(WorkerHeartbeat.seen_at >= fresh)
            )
        checks["database"] = {"ok": True, "detail": "answers"}
        checks["workers"] = {
            "ok": bool(workers),
            "detail": f"{workers} heard from in the last {HEARTBEAT_STALE_S:.0f} s",
        }
    except Exception as exc:
        checks["database"] = {"ok": False, "detail": f"{type(exc).__name__}"}
        checks["workers"] = {"ok": False, "detail": "unknown: the database does not answer"}
    try:
        from backend.worker.queue import huey

        checks["queue"] = {"ok": True, "detail": f"{huey.pending_count()} task(s) waiting"}
    except Exception as exc:
        checks["queue"] = {"ok": False, "detail": f"{type(exc).__name__}"}
    if settings.redis_url:
        import redis

        try:
            client = redis.Redis.from_url(
                settings.redis_url, socket_timeout=0.5, socket_connect_timeout=0.5
            )
            client.ping()
            client.close()
            checks["redis"] = {"ok": True, "detail": "answers"}
        except Exception as exc:
            checks["redis"] = {"ok": False, "detail": f"{type(exc).__name__}"}
    return checks
