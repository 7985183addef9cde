"""How a worker runs a study's session: after live sessions, at most
``REHAB_STUDY_SESSIONS_PER_WORKER`` at once per worker, its process at a lower OS
priority, and the patient's next session chained when it returns.

- Queue priority: study sessions are enqueued with Huey priority ``STUDY_PRIORITY``,
  below a live session's ``LIVE_PRIORITY`` (``backend.worker.queue``: SqliteHuey and
  PriorityRedisHuey both order by priority), so a live session's task is taken before
  every queued study session.
- Cap: a study session that finds the worker's study slots full goes back to the queue
  after ``RETRY_DELAY_S``; the worker's other threads stay free for live sessions.
- Nice: the session runs from a thread of its own that first lowers its own priority
  (``os.nice``; on Linux a thread's nice value is its own, and a process forked from it
  inherits it), so the session process and all its threads run at ``STUDY_NICE`` while
  the worker's other threads and live sessions keep theirs.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable

from backend.config import get_settings

log = logging.getLogger(__name__)

#: nice increment of a study session's process (live sessions keep 0)
STUDY_NICE = 10
#: a study session finding no free study slot is tried again after this long, s
RETRY_DELAY_S = 1.0

_slots_lock = threading.Lock()
_running = 0


def running_study_sessions() -> int:
    with _slots_lock:
        return _running


def _take_slot(cap: int) -> bool:
    global _running
    with _slots_lock:
        if _running >= cap:
            return False
        _running += 1
        return True


def _give_slot() -> None:
    global _running
    with _slots_lock:
        _running -= 1


def run_niced(fn: Callable[[int], None], session_id: int, nice: int = STUDY_NICE) -> None:
    """``fn(session_id)`` in a new thread whose nice value is raised by ``nice`` first."""
    failure: list[BaseException] = []

    def body() -> None:
        try:
            os.nice(nice)
        except OSError:  # not permitted here: run at the worker's priority
            log.warning("session %s: could not lower its priority", session_id)
        try:
            fn(session_id)
        except BaseException as exc:  # re-raised in the caller's thread
            failure.append(exc)

    t = threading.Thread(target=body, name=f"study-session-{session_id}", daemon=True)
    t.start()
    t.join()
    if failure:
        raise failure[0]


def _retry_later(session_id: int) -> None:
    from backend.studies.service import STUDY_PRIORITY
    from backend.worker.tasks import run_session

    run_session.schedule((session_id,), delay=RETRY_DELAY_S, priority=STUDY_PRIORITY)


def run_if_study_session(session_id: int, supervise: Callable[[int], None]) -> bool:
    """Run ``session_id`` as a study session if it is one; False when it is not."""
    from backend.db import get_sessionmaker
    from backend.sessions.models import RehabSession
    from backend.studies import service

    with get_sessionmaker()() as db:
        status = service.study_status(db=db, session_id=session_id)
        if status is None:
            return False
        row = db.get(RehabSession, session_id)
        queued = row is not None and row.status == "queued"
    if not queued:
        return True  # a second copy from the queue, or it ended: nothing to do
    if status != "running":
        log.info("session %s: its study is %s; left queued", session_id, status)
        return True
    if not _take_slot(get_settings().study_sessions_per_worker):
        _retry_later(session_id)
        return True
    try:
        run_niced(supervise, session_id)
    finally:
        _give_slot()
        try:
            service.after_session(session_id)
        except Exception:  # the reaper extends the chain on its next pass
            log.exception("study session %s: next session not started here", session_id)
    return True
