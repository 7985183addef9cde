"""Huey tasks. Huey only dispatches; the supervisor owns the session process."""

from __future__ import annotations

from backend.worker.queue import huey
from backend.worker.supervisor import supervise


@huey.task()
def run_session(session_id: int) -> None:
    """Run (or continue) one session in its own process."""
    supervise(session_id)


def enqueue_session(session_id: int) -> None:
    run_session(session_id)
