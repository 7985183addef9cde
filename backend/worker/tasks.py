"""Huey tasks. Huey only dispatches; the supervisor owns the session process."""

from __future__ import annotations

from backend.worker.queue import LIVE_PRIORITY, huey
from backend.worker.supervisor import supervise


@huey.task(priority=LIVE_PRIORITY)
def run_session(session_id: int) -> None:
    """Run (or continue) one session in its own process."""
    from backend.studies import execution  # a study's sessions: capped, niced, then chained

    if not execution.run_if_study_session(session_id, supervise):
        supervise(session_id)


def enqueue_session(session_id: int) -> None:
    run_session(session_id)
