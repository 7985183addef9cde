"""Session routes: create, read, trials, events, control and the live telemetry socket."""

from __future__ import annotations

import time
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request, Response, WebSocket, status
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session, sessionmaker

from backend import metrics
from backend.api_docs import CHANGE, LOGGED_IN, ONE_OBJECT
from backend.audit import service as audit
from backend.auth import cache as token_cache
from backend.auth.service import hash_token
from backend.db import get_sessionmaker
from backend.deps import (
    LOGIN_SECURITY,
    AccessDep,
    BearerDep,
    Clinician,
    CookieDep,
    CurrentUser,
    SessionDep,
    check_csrf,
    get_access,
    lookup_login,
    request_token,
    session_site_id,
)
from backend.errors import NotAuthenticated
from backend.http_cache import (
    IMMUTABLE,
    NO_STORE,
    NOT_MODIFIED,
    cached,
    none_match,
    not_modified,
    strong_etag,
)
from backend.patients.deps import PatientDep, patient_for
from backend.sessions import estop, lifecycle, live, service
from backend.sessions.deps import SessionIdPath as StateIdPath
from backend.sessions.deps import (
    SessionRowDep,
    authorize_control,
    session_state_json,
    session_with_place,
)
from backend.sessions.schemas import (
    ControlAck,
    ControlRequest,
    EventList,
    EventRead,
    PresetCatalog,
    PresetInfo,
    ProtocolCatalog,
    SessionControlRead,
    SessionCreate,
    SessionList,
    SessionRead,
    StationPresets,
    TrialList,
    TrialRead,
    TrialSamples,
    UnassistedList,
)
from sim.kinds import kinds

router = APIRouter(tags=["sessions"])

#: over for good: no trial is added any more (``interrupted`` can resume)
FINAL_NO_RESUME = tuple(s for s in lifecycle.FINAL_STATUSES if s != "interrupted")


@router.get("/protocols", response_model=ProtocolCatalog, responses=LOGGED_IN)
def list_protocols(_user: CurrentUser) -> ProtocolCatalog:
    """Station kinds: each one's protocol schema (with defaults) and what it emits."""
    return ProtocolCatalog(data=[service.kind_info(k) for _, k in sorted(kinds().items())])


@router.post(
    "/sessions", response_model=SessionRead, status_code=status.HTTP_201_CREATED, responses=CHANGE
)
def create_session(
    body: SessionCreate, db: SessionDep, access: AccessDep, user: Clinician
) -> SessionRead:
    """Queue a session; a worker picks it up.

    A protocol ``max_pulse_width_us`` above the patient's limit is clipped to that
    limit (recorded as a session event), never refused.
    """
    from backend.worker.tasks import enqueue_session

    patient_for(db=db, access=access, patient_id=body.patient_id, write=True)
    row = service.create(db=db, body=body, created_by_id=user.id)
    audit.commit_with(
        db=db,
        action="create",
        object_type="session",
        object_id=row.id,
        user=user,
        site_id=session_site_id(db=db, session_id=row.id),
        new={"patient_id": row.patient_id, "kind": row.kind, "protocol": row.protocol},
    )
    enqueue_session(row.id)
    return service.session_read(row)


@router.get(
    "/sessions/{session_id}",
    response_model=SessionRead,
    responses=ONE_OBJECT,
    # the credentials are read in ``session_state_json`` by the same two schemes that
    # ``BearerDep`` and ``CookieDep`` declare: the document says so as for every route
    openapi_extra={"security": LOGIN_SECURITY},
)
async def get_session(session_id: StateIdPath, request: Request) -> Response:
    """Status, progress and the viewer address of one session (never cached: `no-store`)."""
    # serialised once, in the read's thread: the model was built from the row there
    return Response(
        await session_state_json(session_id, request),
        media_type="application/json",
        headers={"Cache-Control": NO_STORE},
    )


@router.get("/patients/{patient_id}/sessions", response_model=SessionList, responses=ONE_OBJECT)
def list_patient_sessions(patient: PatientDep, db: SessionDep) -> SessionList:
    """A patient's sessions, newest first."""
    rows, count = service.list_for_patient(db=db, patient_id=patient.id)
    return SessionList(data=[service.session_read(r) for r in rows], count=count)


@router.get(
    "/patients/{patient_id}/unassisted-tracking",
    response_model=UnassistedList,
    responses=ONE_OBJECT,
)
def list_unassisted_tracking(patient: PatientDep, db: SessionDep) -> UnassistedList:
    """Unassisted tracking errors at the start and end of each of the patient's sessions."""
    rows = service.unassisted_tracking(db=db, patient_id=patient.id)
    return UnassistedList(data=rows, count=len(rows))


@router.get(
    "/sessions/{session_id}/trials",
    response_model=TrialList,
    responses={**ONE_OBJECT, **NOT_MODIFIED},
)
def list_trials(row: SessionRowDep, db: SessionDep, request: Request) -> Response:
    """The session's finished trials, in order.

    Once the session is over (completed, stopped, failed) the list never changes: it
    carries a strong `ETag` and `Cache-Control: private, max-age=86400`, and
    `If-None-Match` with that tag answers 304. While the session may still add trials
    (interrupted ones included: they can resume), `no-store`.
    """
    rows = service.trials(db=db, session_id=row.id)
    body = TrialList(data=[TrialRead.model_validate(t) for t in rows], count=len(rows))
    data = body.model_dump_json().encode()
    if row.status not in FINAL_NO_RESUME:
        return Response(data, media_type="application/json", headers={"Cache-Control": NO_STORE})
    return cached(request, strong_etag(data), data, "application/json")


@router.get(
    "/sessions/{session_id}/trials/{index}/samples",
    response_model=TrialSamples,
    responses={**ONE_OBJECT, **NOT_MODIFIED},
)
def get_trial_samples(
    row: SessionRowDep,
    db: SessionDep,
    request: Request,
    index: Annotated[int, Path(ge=0, le=2**31 - 1)],
    max_points: Annotated[int, Query(ge=10, le=100_000)] = 2000,
) -> Response:
    """One trial's per-sample time series (columns and units in ``schema``).

    A stored trial never changes: the answer carries a strong `ETag` (from the trial,
    its stored samples and `max_points`) and `Cache-Control: private, max-age=86400`;
    `If-None-Match` with that tag answers 304 without decoding the samples.
    """
    trial = service.get_trial_or_raise(db=db, session_id=row.id, index=index)
    etag = strong_etag("samples", trial.id, trial.index, max_points, trial.samples)
    if none_match(request, etag):
        return not_modified(etag, IMMUTABLE)
    body = service.trial_samples(trial=trial, max_points=max_points)
    return cached(request, etag, body.model_dump_json(by_alias=True).encode(), "application/json")


@router.get("/sessions/{session_id}/events", response_model=EventList, responses=ONE_OBJECT)
def list_events(row: SessionRowDep, db: SessionDep) -> EventList:
    """What happened in the session: starts, control commands, safety trips."""
    rows = service.events(db=db, session_id=row.id)
    return EventList(data=[EventRead.model_validate(e) for e in rows], count=len(rows))


SessionIdPath = Annotated[int, Path(ge=1, le=2**31 - 1)]


@router.post("/sessions/{session_id}/control", response_model=SessionControlRead, responses=CHANGE)
async def control_session(
    session_id: SessionIdPath,
    body: ControlRequest,
    request: Request,
    response: Response,
    bearer: BearerDep,
    cookie: CookieDep,
) -> SessionControlRead:
    """Pause, resume, stop, e-stop or reset a session.

    After an e-stop, ``ack.commands`` holds every command read back from the plant after
    zeroing, and ``ack.zeroed_at`` (and header ``X-Commands-Zeroed-At``) the Unix time at
    which they were all zero; it is absent when they were not. An e-stop of a session that
    is queued or starting is latched (``ack.latched``), never refused.

    The e-stop of a live session takes a path of its own (``backend.sessions.estop``):
    on the event loop, with a cached token and permission check, delivered before any
    other database work, audited after (``ack.audit``). Other commands and other states
    take the ordinary path.
    """
    token, via_cookie = request_token(request, bearer, cookie)
    if body.command == "estop":
        started = time.perf_counter()
        outcome = "failed"
        try:
            fast = await _fast_estop(session_id, token, via_cookie, request)
            if fast is None:
                # the ordinary path, on the e-stop's own threads and connections
                fast = await estop.off_loop(
                    _control, estop.private_sessions(), session_id, token, via_cookie, request, body
                )
            ack = fast[1]
            outcome = (
                "latched"
                if ack.latched
                else "zeroed"
                if ack.zeroed_at is not None
                else "not_zeroed"
            )
            return _answer(response, *fast)
        finally:
            metrics.observe_estop(time.perf_counter() - started, outcome)
    return _answer(
        response,
        *await run_in_threadpool(
            _control, get_sessionmaker(), session_id, token, via_cookie, request, body
        ),
    )


async def _fast_estop(
    session_id: int, token: str, via_cookie: bool, request: Request
) -> tuple[SessionRead, ControlAck] | None:
    """The e-stop of a live session the user may control; None for the ordinary path."""
    login = token_cache.cache.get(hash_token(token))
    if login is None:
        login = await estop.off_loop(_login_on_private_pool, token)
        if login is None:
            raise NotAuthenticated("token invalid, expired or revoked")
    check_csrf(request, login, via_cookie)
    route = estop.cached_route(session_id)
    if route is None or not route.deliverable:
        route = await estop.off_loop(estop.load_route, session_id)
    if (
        route is None
        or not route.deliverable
        or not estop.may_control(login, route.site_id, route.study_id)
    ):
        return None  # not found, not live, or refused: the ordinary path answers and audits
    ack = await estop.off_loop(estop.deliver, route, login)
    read, outcome = await estop.off_loop(estop.delivered, route, login, ack)
    return read, _ack(ack, audit=outcome)


def _login_on_private_pool(token: str) -> token_cache.CachedLogin | None:
    with estop.private_sessions()() as db:
        return lookup_login(db, token)


def _control(
    sessions: sessionmaker[Session],
    session_id: int,
    token: str,
    via_cookie: bool,
    request: Request,
    body: ControlRequest,
) -> tuple[SessionRead, ControlAck]:
    """The ordinary control path: one database session, every check, then the command."""
    with sessions() as db:
        login = lookup_login(db, token)
        if login is None:
            raise NotAuthenticated("token invalid, expired or revoked")
        check_csrf(request, login, via_cookie)
        user = db.merge(login.user, load=False)
        access = get_access(user, db)
        row, site_id, study_id = session_with_place(db=db, session_id=session_id)
        authorize_control(
            db=db, access=access, session_id=row.id, site_id=site_id, study_id=study_id
        )
        before = row.status
        row, ack = service.control(db=db, row=row, command=body.command, user_id=user.id)
        audit.commit_with(
            db=db,
            action="session_control",
            object_type="session",
            object_id=row.id,
            user=user,
            site_id=site_id,
            old={"status": before},
            new={"status": row.status, "command": body.command},
        )
        read = service.session_read(row)
        estop.remember(row, site_id, read, study_id=study_id)
        if body.command == "estop" and ack.get("ok") and ack.get("status"):
            # delivered to a live process: its row write follows its ack
            read = read.model_copy(update={"status": str(ack["status"]), "active": True})
        return read, _ack(ack, audit="written" if body.command == "estop" else None)


def _ack(ack: dict[str, Any], *, audit: str | None) -> ControlAck:
    return ControlAck(
        latched=bool(ack.get("latched", False)),
        commands=ack.get("commands"),
        zeroed_at=ack.get("zeroed_at"),
        received_at=ack.get("received_at"),
        via=ack.get("via"),
        audit=audit,  # type: ignore[arg-type]
    )


def _answer(response: Response, read: SessionRead, ack: ControlAck) -> SessionControlRead:
    if ack.zeroed_at is not None:
        response.headers["X-Commands-Zeroed-At"] = repr(float(ack.zeroed_at))
    if ack.received_at is not None:
        response.headers["X-Command-Received-At"] = repr(float(ack.received_at))
    return SessionControlRead(**read.model_dump(), ack=ack)


@router.websocket("/sessions/{session_id}/live")
async def live_telemetry(websocket: WebSocket, session_id: int) -> None:
    """Telemetry frames (trial, phase, error, commands) at 10-25 Hz, newest first."""
    await live.serve(websocket, session_id)


@router.get("/presets", response_model=PresetCatalog, responses=LOGGED_IN)
def list_presets(_user: CurrentUser) -> PresetCatalog:
    """Clinical presets per station kind, and the protocol fields a therapist sets."""
    from sim.presets import CLINICAL_FIELDS, SIMULATION_FIELDS, presets_for

    return PresetCatalog(
        data=[
            StationPresets(
                kind=name,
                clinical_fields=list(CLINICAL_FIELDS.get(name, ())),
                simulation_fields=list(SIMULATION_FIELDS.get(name, ())),
                presets=[
                    PresetInfo(name=p.name, title=p.title, protocol=dict(p.protocol))
                    for p in presets_for(name)
                ],
            )
            for name in sorted(kinds())
        ]
    )
