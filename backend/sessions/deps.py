"""The session lookup shared by the session and export routers."""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime
from functools import lru_cache
from typing import Annotated, Any, NamedTuple, cast

import anyio
import anyio.to_thread
from fastapi import Depends, Path, Request
from sqlalchemy import Engine, Select, bindparam, create_engine, select
from sqlalchemy.exc import DBAPIError, OperationalError
from sqlalchemy.orm import Session

from backend.auth import cache as token_cache
from backend.auth.service import hash_token
from backend.config import get_settings
from backend.db import get_sessionmaker
from backend.deps import (
    Access,
    AccessDep,
    SessionDep,
    authorize,
    bearer_scheme,
    check_csrf,
    cookie_scheme,
    deny,
    get_access,
    lookup_login,
    may_control_study_session,
    request_token,
)
from backend.errors import NotAuthenticated, NotFound, NotPermitted
from backend.patients.models import Patient
from backend.sessions import estop, lifecycle, service
from backend.sessions.models import RehabSession
from backend.sessions.schemas import SessionRead

SessionIdPath = Annotated[int, Path(ge=1, le=2**31 - 1)]


def _with_site(session_id: int) -> Select[RehabSession, int, int | None]:
    return (
        select(RehabSession, Patient.site_id, Patient.study_id)
        .join(Patient, Patient.id == RehabSession.patient_id)
        .where(RehabSession.id == session_id)
    )


def session_with_site(*, db: Session, session_id: int) -> tuple[RehabSession, int | None]:
    """The session and its patient's site (sessions follow it), in one query; 404 if none."""
    row, site_id, _ = session_with_place(db=db, session_id=session_id)
    return row, site_id


def session_with_place(
    *, db: Session, session_id: int
) -> tuple[RehabSession, int | None, int | None]:
    """The session, its patient's site and the study the patient belongs to (None for a
    clinical patient), in one query; 404 if none."""
    found = db.execute(_with_site(session_id)).first()
    if found is None:
        raise NotFound(f"session {session_id} not found")
    return found[0], found[1], found[2]


def authorize_control(
    *, db: Session, access: Access, session_id: int, site_id: int | None, study_id: int | None
) -> None:
    """The permission to control (pause, resume, stop, e-stop, reset) a session.

    Out of the user's reach: 404, as if it did not exist. An admin, and a therapist of the
    session's site, control every session there (clinical and study sessions alike). A
    researcher controls the sessions of the virtual patients of the studies of their own
    site (``backend.deps.may_control_study_session``) and never a clinical session: 403
    with the reason, audited.
    """
    authorize(
        db=db,
        access=access,
        action="read",
        site_id=site_id,
        object_type="session",
        object_id=session_id,
    )
    if access.allowed("write", site_id) or may_control_study_session(access, site_id, study_id):
        return
    role = access.user.role
    if role != "researcher":
        why = f"needs role admin or therapist, you are {role}"
    elif study_id is None:
        why = (
            f"session {session_id} is a clinical session: a researcher controls only the "
            "sessions of the virtual patients of their studies"
        )
    else:
        why = (
            f"session {session_id} belongs to study {study_id} of another site: a researcher "
            "controls only the sessions of their own site's studies"
        )
    raise deny(
        db=db,
        access=access,
        refusal=NotPermitted,
        object_type="session",
        object_id=session_id,
        why=why,
    )


def readable_session(
    *, db: Session, access: Access, session_id: int
) -> tuple[RehabSession, SessionRead | None]:
    """A session the user may read (404 otherwise), and its read when it is live."""
    row, site_id, study_id = session_with_place(db=db, session_id=session_id)
    authorize(
        db=db,
        access=access,
        action="read",
        site_id=site_id,
        object_type="session",
        object_id=session_id,
    )
    # every read of a live session keeps the way to it warm for its next e-stop
    live = row.status in lifecycle.ACTIVE_STATUSES
    read = service.session_read(row) if live else None
    estop.remember(row, site_id, read, study_id=study_id)
    return row, read


def valid_session(session_id: SessionIdPath, db: SessionDep, access: AccessDep) -> RehabSession:
    """A session the user may read: sessions follow their patient's site (404 otherwise)."""
    return readable_session(db=db, access=access, session_id=session_id)[0]


SessionRowDep = Annotated[RehabSession, Depends(valid_session)]


#: threads reading session states at once: fewer than the pool's connections (10), so a
#: burst of polls neither opens and closes overflow connections nor crowds the GIL
STATE_READERS = 8
_state_readers: anyio.CapacityLimiter | None = None

#: what ``GET /sessions/{id}`` reads: the columns of ``SessionRead`` (``viewer_address``
#: for its ``viewer_url``), the way to the session for the e-stop path
#: (``estop.remember``) and the patient's site and study for the access check, in one
#: statement built once. Not the row's learning memory (``controller_state``, the npz
#: bytes a live session rewrites after every trial) nor anything else nobody reads.
_STATE_COLUMNS = (
    RehabSession.id,
    RehabSession.patient_id,
    RehabSession.kind,
    RehabSession.pacing,
    RehabSession.protocol,
    RehabSession.status,
    RehabSession.trials_total,
    RehabSession.trials_done,
    RehabSession.current_trial,
    RehabSession.viewer_address,
    RehabSession.error_unit,
    RehabSession.created_at,
    RehabSession.started_at,
    RehabSession.finished_at,
    RehabSession.worker_id,
    RehabSession.lease_until,
    RehabSession.detail,
    RehabSession.control_address,
    RehabSession.control_secret,
)
_STATE: Select[Any] = (
    select(*_STATE_COLUMNS, Patient.site_id, Patient.study_id)
    .join(Patient, Patient.id == RehabSession.patient_id)
    .where(RehabSession.id == bindparam("session_id"))
)


async def session_state_json(session_id: int, request: Request) -> bytes:
    """``GET /sessions/{id}``: the session's JSON, in one thread and one database
    connection: the login (cached), the access decision and the session with its site
    in one query. The dashboards poll it; the route resolves no dependency but its path
    parameter (the credentials are read here by the same security schemes)."""
    global _state_readers
    bearer = await bearer_scheme(request)
    cookie = await cookie_scheme(request)
    token, via_cookie = request_token(request, bearer, cookie)
    if _state_readers is None:
        _state_readers = anyio.CapacityLimiter(STATE_READERS)
    return await anyio.to_thread.run_sync(
        _session_state, session_id, request, token, via_cookie, limiter=_state_readers
    )


@lru_cache(maxsize=2)
def _reads_engine(url: str) -> Engine | None:
    """PostgreSQL: a small pool for the permitted state reads alone, in autocommit (they
    only read) and without the pool's pre-ping round trip: a connection found dead is
    dropped and the read tried once more. SQLite: None (nothing to ping)."""
    if url.startswith("sqlite"):
        return None
    return create_engine(
        url,
        pool_size=STATE_READERS,
        max_overflow=0,
        pool_pre_ping=False,
        isolation_level="AUTOCOMMIT",
    )


class _StateRow(NamedTuple):
    """One row of ``_STATE``, its columns by name as ``service.session_read`` and
    ``estop.remember`` read them (a ``RehabSession`` to them: they read only these)."""

    id: int
    patient_id: int
    kind: str
    pacing: str
    protocol: dict[str, Any]
    status: str
    trials_total: int
    trials_done: int
    current_trial: int | None
    viewer_address: str | None
    error_unit: str
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    worker_id: str | None
    lease_until: datetime | None
    detail: str | None
    control_address: str | None
    control_secret: str | None
    site_id: int | None
    study_id: int | None


if _StateRow._fields != tuple(c.key for c in _STATE.selected_columns):
    raise RuntimeError("_StateRow does not name the columns of _STATE in order")


@lru_cache(maxsize=2)
def _state_statement(engine: Engine) -> tuple[str, tuple[Callable[[Any], Any] | None, ...]]:
    """``_STATE`` compiled once for the engine's dialect, and each column's result
    processing as SQLAlchemy applies it (``UTCDateTime``: aware UTC datetimes)."""
    dialect = engine.dialect
    processors = tuple(
        c.type.dialect_impl(dialect).result_processor(dialect, None)
        for c in _STATE.selected_columns
    )
    return str(_STATE.compile(dialect=dialect)), processors


def _fetch_state(engine: Engine, session_id: int) -> _StateRow | None:
    """``_STATE`` for one session on the driver's cursor: the statement was compiled
    once, the driver prepares it on each connection, and no result object is built
    (that was half of the read's cost in this thread). Errors are SQLAlchemy's, as
    from ``Connection.execute`` (a lost connection is invalidated), and the statement
    events fire as they do there."""
    sql, processors = _state_statement(engine)
    params = {"session_id": session_id}
    with engine.connect() as conn:
        dbapi_conn = conn.connection.dbapi_connection
        assert dbapi_conn is not None
        cursor = dbapi_conn.cursor()
        try:
            # the engine's statement events fire as for ``execute`` (statement counts)
            conn.dispatch.before_cursor_execute(conn, cursor, sql, params, None, False)
            cursor.execute(sql, params)
            conn.dispatch.after_cursor_execute(conn, cursor, sql, params, None, False)
            values = cursor.fetchone()
        except engine.dialect.loaded_dbapi.Error as exc:
            lost = engine.dialect.is_disconnect(exc, dbapi_conn, None)
            if lost:
                conn.invalidate(exc)
            raise DBAPIError.instance(
                sql, params, exc, engine.dialect.loaded_dbapi.Error, connection_invalidated=lost
            ) from exc
        finally:
            cursor.close()
    if values is None:
        return None
    return _StateRow(*(v if p is None else p(v) for p, v in zip(processors, values, strict=True)))


def _permitted_state(
    session_id: int, request: Request, token: str, via_cookie: bool
) -> bytes | None:
    """The JSON of a session the (cached) login may read; None leaves everything else
    (a login not in the cache, a session absent or out of reach: audited) to the
    ordinary path."""
    engine = _reads_engine(get_settings().sqlalchemy_url)
    login = token_cache.cache.get(hash_token(token)) if engine is not None else None
    if engine is None or login is None:
        return None
    check_csrf(request, login, via_cookie)
    found: _StateRow | None = None
    for attempt in (1, 2):
        try:
            found = _fetch_state(engine, session_id)
            break
        except OperationalError as exc:
            if attempt == 2 or not exc.connection_invalidated:
                raise
    if found is None:
        return None
    with Session(engine) as db:  # a connection only for a researcher's granted sites
        access = get_access(login.user, db)
    if not access.allowed("read", found.site_id):
        return None
    # both read only the row's columns by name: ``_STATE`` has every one they read
    row = cast(RehabSession, found)
    read = service.session_read(row)
    live = found.status in lifecycle.ACTIVE_STATUSES
    estop.remember(
        row,
        found.site_id,
        read if live else None,
        study_id=found.study_id,
    )
    return read.model_dump_json().encode()


def _session_state(session_id: int, request: Request, token: str, via_cookie: bool) -> bytes:
    fast = _permitted_state(session_id, request, token, via_cookie)
    if fast is not None:
        return fast
    with get_sessionmaker()() as db:
        # reads only: no transaction, so no ROLLBACK round trip when the connection goes
        # back to the pool (and the driver keeps its prepared statements)
        db.connection(execution_options={"isolation_level": "AUTOCOMMIT"})
        login = lookup_login(db, token)
        if login is None:
            raise NotAuthenticated("token invalid, expired or revoked")
        check_csrf(request, login, via_cookie)
        access = get_access(db.merge(login.user, load=False), db)
        row, read = readable_session(db=db, access=access, session_id=session_id)
        return (read if read is not None else service.session_read(row)).model_dump_json().encode()
