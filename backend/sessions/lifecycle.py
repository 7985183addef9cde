"""The session lifecycle: the one list of statuses and the only writer of a session's status.

Every change of ``rehab_session.status`` is a :func:`transition`: a compare-and-set
``UPDATE ... WHERE status IN (<the event's sources>)`` from the state machine
:data:`TRANSITIONS`, so two writers racing (the API, the lease reaper, the session
process, ``rehab demo``) can never both win, and a session never moves along an
edge that is not declared. The API, the reaper, the session process and the demo
call it; nothing else assigns a status.
"""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from typing import Any, Literal, get_args

from sqlalchemy import update
from sqlalchemy.orm import Session

from backend.sessions.models import RehabSession, SessionEvent

__all__ = [
    "ACTIVE_STATUSES",
    "CONTROLLED_STATUSES",
    "FINAL_STATUSES",
    "LIVE_STATUSES",
    "STATUSES",
    "TRANSITIONS",
    "Event",
    "SessionStatus",
    "transition",
]

SessionStatus = Literal[
    "queued",
    "starting",
    "running",
    "paused",
    "estopped",
    "completed",
    "stopped",
    "interrupted",
    "failed",
]
#: every status, in lifecycle order
STATUSES: tuple[SessionStatus, ...] = get_args(SessionStatus)
#: a session process holds the session (its lease is renewed); ``starting``: claimed by a
#: worker, its process not yet taking commands (an e-stop then is latched here, in the row)
LIVE_STATUSES: tuple[SessionStatus, ...] = ("starting", "running", "paused", "estopped")
#: its process takes commands over the bus
CONTROLLED_STATUSES: tuple[SessionStatus, ...] = ("running", "paused", "estopped")
#: not over yet: waiting for a worker or held by one
ACTIVE_STATUSES: tuple[SessionStatus, ...] = ("queued", *LIVE_STATUSES)
#: over; only ``interrupted`` can be taken up again (resume)
FINAL_STATUSES: tuple[SessionStatus, ...] = ("completed", "stopped", "interrupted", "failed")

Event = Literal[
    "claim",
    "ready",
    "pause",
    "resume",
    "estop",
    "protective_stop",
    "reset",
    "stop",
    "complete",
    "interrupt",
    "requeue",
    "fail",
]

#: event -> (the statuses it leaves from, the status it leads to)
TRANSITIONS: Mapping[Event, tuple[tuple[SessionStatus, ...], SessionStatus]] = {
    "claim": (("queued",), "starting"),  # a worker takes the session
    # its process takes commands: only now is it "running" (an e-stop sent while it was
    # starting has made it "estopped" instead, and the process begins held)
    "ready": (("starting",), "running"),
    "pause": (("running",), "paused"),
    "resume": (("paused",), "running"),
    "estop": (LIVE_STATUSES, "estopped"),
    "protective_stop": (("running", "paused"), "estopped"),  # the station's own safety
    "reset": (("estopped",), "paused"),  # never straight back to motion
    "stop": (("queued", *LIVE_STATUSES, "interrupted"), "stopped"),
    "complete": (("running", "paused"), "completed"),
    "interrupt": (LIVE_STATUSES, "interrupted"),  # the session process is gone
    "requeue": (("interrupted",), "queued"),  # resume an interrupted session
    "fail": (ACTIVE_STATUSES, "failed"),
}

assert {s for src, _ in TRANSITIONS.values() for s in src} <= set(STATUSES)
assert {dst for _, dst in TRANSITIONS.values()} <= set(STATUSES)


def sources(event: Event) -> tuple[SessionStatus, ...]:
    """The statuses ``event`` may leave from."""
    return TRANSITIONS[event][0]


def target(event: Event) -> SessionStatus:
    """The status ``event`` leads to."""
    return TRANSITIONS[event][1]


def transition(
    *,
    db: Session,
    session_id: int,
    event: Event,
    worker_id: str | None = None,
    only_from: tuple[SessionStatus, ...] | None = None,
    values: Mapping[str, Any] | None = None,
    note: str | None = None,
    event_kind: str | None = None,
    at: datetime | None = None,
    commit: bool = True,
) -> bool:
    """Move session ``session_id`` along ``event`` if it is in one of the event's sources.

    Parameters
    ----------
    worker_id
        Fencing: only when the session is held by this worker.
    only_from
        A narrower set of sources (e.g. ``stop`` of a queued session only).
    values
        Other columns set in the same ``UPDATE``.
    note
        When given, a ``SessionEvent`` with this detail is added (only if the
        transition happened), of kind ``event_kind`` (default: the event's name).

    Returns whether this call changed the status (compare-and-set).
    """
    allowed = sources(event)
    if only_from is not None:
        if not set(only_from) <= set(allowed):
            raise ValueError(f"{event}: {only_from} are not all sources of the event")
        allowed = only_from
    stmt = update(RehabSession).where(
        RehabSession.id == session_id, RehabSession.status.in_(allowed)
    )
    if worker_id is not None:
        stmt = stmt.where(RehabSession.worker_id == worker_id)
    result = db.execute(stmt.values(status=target(event), **dict(values or {})))
    changed = bool(getattr(result, "rowcount", 0) == 1)
    if changed and note is not None:
        extra = {"at": at} if at is not None else {}
        kind = event_kind or event
        db.add(SessionEvent(session_id=session_id, kind=kind, detail=note, **extra))
    if commit:
        db.commit()
    return changed
