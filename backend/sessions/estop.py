"""The e-stop path: ordinary traffic cannot slow it.

``POST /api/sessions/{id}/control`` with ``{"command": "estop"}`` is served on the event
loop, not in the request thread pool where reads queue. For a live session it:

1. checks the token against the in-process token cache (``backend.auth.cache``) and
   the permission against a cached route to the session (its site, the study its
   patient belongs to, status, control address and secret, remembered whenever the
   session is read);
2. delivers the command to the session process on a thread pool of its own, before
   any other database work;
3. only then writes the audit row, on a connection pool of its own. If the database
   is down the row waits in memory and is written when it returns; the answer's
   ``ack.audit`` says which.

Anything else (a cache miss, a session queued or starting, a refusal to audit) takes
the ordinary path, on the same private thread and connection pools.
"""

from __future__ import annotations

import asyncio
import contextvars
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Any, TypeVar

from sqlalchemy import select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from backend.audit import service as audit
from backend.auth.cache import CachedLogin
from backend.config import get_settings
from backend.db import make_engine
from backend.deps import Access, may_control_study_session
from backend.errors import Conflict, Unavailable
from backend.patients.models import Patient
from backend.sessions import lifecycle
from backend.sessions.models import RehabSession
from backend.sessions.schemas import SessionRead
from backend.worker import bus

log = logging.getLogger("rehab.estop")

#: how long a remembered route to a session is trusted (a stale one fails delivery and
#: is looked up again)
ROUTE_TTL_S = 30.0

_T = TypeVar("_T")

_executor_lock = threading.Lock()
_executor: Any = None


def _pool() -> Any:
    global _executor
    with _executor_lock:
        if _executor is None:
            from concurrent.futures import ThreadPoolExecutor

            _executor = ThreadPoolExecutor(max_workers=4, thread_name_prefix="estop")
        return _executor


async def off_loop(fn: Callable[..., _T], *args: Any, **kwargs: Any) -> _T:
    """Run blocking ``fn`` on the e-stop path's own threads (never the request pool)."""
    loop = asyncio.get_running_loop()
    context = contextvars.copy_context()  # the request id goes along
    return await loop.run_in_executor(_pool(), partial(context.run, fn, *args, **kwargs))


def private_sessions() -> sessionmaker[Session]:
    """Database sessions on a connection pool of the e-stop path's own."""
    return _private_sessions(get_settings().sqlalchemy_url)


@lru_cache
def _private_sessions(url: str) -> sessionmaker[Session]:
    return sessionmaker(bind=make_engine(url), expire_on_commit=False)


def reset() -> None:
    """Forget every route, held audit row and private pool (tests switch databases)."""
    with _routes_lock:
        _routes.clear()
    with _pending_lock:
        _pending.clear()
    _private_sessions.cache_clear()


# ------------------------------------------------------------------ routes to sessions


@dataclass(frozen=True)
class Route:
    session_id: int
    site_id: int | None
    status: str
    control_address: str | None
    control_secret: str | None
    read: SessionRead | None
    at: float
    #: the study of the session's patient (None: a clinical session)
    study_id: int | None = None

    @property
    def deliverable(self) -> bool:
        return self.status in ("running", "paused") and bool(
            self.control_secret and (self.control_address or get_settings().redis_url)
        )


_routes: dict[int, Route] = {}
_routes_lock = threading.Lock()


def remember(
    row: RehabSession,
    site_id: int | None,
    read: SessionRead | None = None,
    *,
    study_id: int | None = None,
) -> None:
    """Keep the way to a live session for its next e-stop (called on every read of it).

    ``study_id`` is the study of the session's patient; a route remembered without it is
    that of a clinical session (a researcher's e-stop of it takes the ordinary path)."""
    if row.status not in lifecycle.ACTIVE_STATUSES:
        forget(row.id)
        return
    route = Route(
        session_id=row.id,
        site_id=site_id,
        status=row.status,
        control_address=row.control_address,
        control_secret=row.control_secret,
        read=read,
        at=time.monotonic(),
        study_id=study_id,
    )
    with _routes_lock:
        _routes[row.id] = route
        if len(_routes) > 4096:
            oldest = min(_routes.values(), key=lambda r: r.at)
            del _routes[oldest.session_id]


def forget(session_id: int) -> None:
    with _routes_lock:
        _routes.pop(session_id, None)


def cached_route(session_id: int) -> Route | None:
    with _routes_lock:
        route = _routes.get(session_id)
    if route is None or time.monotonic() - route.at > ROUTE_TTL_S:
        return None
    return route


def load_route(session_id: int) -> Route | None:
    """One query on the private pool; None when the session does not exist."""
    from backend.sessions.service import session_read

    with private_sessions()() as db:
        row = db.get(RehabSession, session_id)
        if row is None:
            return None
        site_id, study_id = db.execute(
            select(Patient.site_id, Patient.study_id).where(Patient.id == row.patient_id)
        ).one()
        read = session_read(row)
        remember(row, site_id, read, study_id=study_id)
        return Route(
            session_id=row.id,
            site_id=site_id,
            status=row.status,
            control_address=row.control_address,
            control_secret=row.control_secret,
            read=read,
            at=time.monotonic(),
            study_id=study_id,
        )


def may_control(login: CachedLogin, site_id: int | None, study_id: int | None = None) -> bool:
    """The write permission of ``backend.deps.Access.allowed`` for a clinician, and the
    control of a study's session by a researcher of its site
    (``backend.deps.may_control_study_session``: never a clinical session)."""
    role = login.user.role
    if not login.user.is_active:
        return False
    if role == "admin":
        return True
    if role == "researcher" and study_id is not None:
        # the rule does not read the researcher's granted sites: no query on this path
        return may_control_study_session(Access(login.user, frozenset()), site_id, study_id)
    return role == "therapist" and site_id is not None and site_id == login.user.site_id


# ------------------------------------------------------------------ audit after delivery


_pending: deque[dict[str, Any]] = deque()
_pending_lock = threading.Lock()
_flusher: threading.Thread | None = None


def _write_audit(entry: dict[str, Any]) -> None:
    with private_sessions()() as db:
        audit.commit_with(db=db, **entry)


def audit_after_delivery(entry: dict[str, Any]) -> str:
    """Write the e-stop's audit row, or hold it in memory while the database is down."""
    with _pending_lock:
        waiting = bool(_pending)
    if not waiting:
        try:
            _write_audit(entry)
            return "written"
        except OperationalError as exc:
            log.warning("e-stop audit row held in memory (database down): %s", exc.orig)
    with _pending_lock:
        _pending.append(entry)
    _start_flusher()
    return "queued"


def pending_audit_rows() -> int:
    with _pending_lock:
        return len(_pending)


def _start_flusher() -> None:
    global _flusher
    with _pending_lock:
        if _flusher is not None and _flusher.is_alive():
            return
        _flusher = threading.Thread(target=_flush_loop, name="estop-audit", daemon=True)
        _flusher.start()


def flush_pending(*, retries: int = 1) -> int:
    """Write held audit rows in order; returns how many are still held."""
    for _ in range(retries):
        while True:
            with _pending_lock:
                if not _pending:
                    return 0
                entry = _pending[0]
            try:
                _write_audit(entry)
            except OperationalError:
                break
            with _pending_lock:
                _pending.popleft()
    return pending_audit_rows()


def _flush_loop() -> None:
    delay = 0.2
    while flush_pending():
        time.sleep(delay)
        delay = min(2.0, delay * 2)
    log.info("e-stop audit rows written after the database returned")


def ack_status(route: Route, ack: bus.Ack) -> str:
    return str(ack.get("status") or route.status)


def delivered(route: Route, login: CachedLogin, ack: bus.Ack) -> tuple[SessionRead, str]:
    """After delivery: the audit row, then the session as it is now (or as last known)."""
    from backend.sessions.service import session_read

    status = ack_status(route, ack)
    outcome = audit_after_delivery(
        {
            "action": "session_control",
            "object_type": "session",
            "object_id": route.session_id,
            "user": login.user,
            "site_id": route.site_id,
            "old": {"status": route.status},
            "new": {"status": status, "command": "estop", "via": ack.get("via")},
        }
    )
    read: SessionRead | None = None
    try:
        with private_sessions()() as db:
            row = db.get(RehabSession, route.session_id)
            if row is not None:
                read = session_read(row)
    except OperationalError:
        read = route.read
    if read is None:
        zeroed = ack.get("zeroed_at")
        raise Unavailable(
            "e-stop delivered"
            + (f" (commands read back zero at {zeroed:.3f})" if zeroed else "")
            + f"; the database is unreachable, the audit row is {outcome}"
        )
    # the process's row write follows its ack: the status is the process's word
    return read.model_copy(update={"status": status, "active": True}), outcome


def deliver(route: Route, login: CachedLogin) -> bus.Ack:
    """Send the e-stop; a stale route is looked up once more."""
    try:
        ack = _send(route, login)
    except bus.BusError as first:
        fresh = load_route(route.session_id)
        if fresh is None or not fresh.deliverable or fresh.control_secret == route.control_secret:
            raise _not_delivered(first) from first
        try:
            ack = _send(fresh, login)
        except bus.BusError as exc:
            raise _not_delivered(exc) from exc
    if not ack.get("ok"):
        raise Conflict(str(ack.get("error", "command refused")))
    return ack


def _not_delivered(exc: Exception) -> Unavailable:
    return Unavailable(
        f"e-stop not delivered: session process not reachable ({exc}). A session whose "
        "bus is down holds itself in a protective stop (every command zeroed) within "
        "250 ms; a session whose worker died is interrupted."
    )


def _send(route: Route, login: CachedLogin) -> bus.Ack:
    return bus.send_control(
        session_id=route.session_id,
        control_address=route.control_address,
        redis_url=get_settings().redis_url,
        command="estop",
        secret=route.control_secret,
        user_id=login.user_id,
        direct=True,  # scaled: the endpoint first, Redis if it cannot be reached
    )
