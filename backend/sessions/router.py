"""Session routes: create, read, trials, events, control and the live telemetry socket."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Response, WebSocket, status

from backend.api_docs import CHANGE, LOGGED_IN, ONE_OBJECT
from backend.audit import service as audit
from backend.deps import (
    AccessDep,
    Clinician,
    CurrentUser,
    SessionDep,
    authorize,
    session_site_id,
)
from backend.patients.deps import PatientDep, patient_for
from backend.sessions import live, service
from backend.sessions.deps import SessionRowDep
from backend.sessions.schemas import (
    ControlAck,
    ControlRequest,
    EventList,
    EventRead,
    ProtocolCatalog,
    SessionControlRead,
    SessionCreate,
    SessionList,
    SessionRead,
    TrialList,
    TrialRead,
    TrialSamples,
    UnassistedList,
)
from sim.kinds import kinds

router = APIRouter(tags=["sessions"])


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


@router.get("/sessions/{session_id}", response_model=SessionRead, responses=ONE_OBJECT)
def get_session(row: SessionRowDep) -> SessionRead:
    """Status, progress and the viewer address of one session."""
    return service.session_read(row)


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


@router.get("/sessions/{session_id}/trials", response_model=TrialList, responses=ONE_OBJECT)
def list_trials(row: SessionRowDep, db: SessionDep) -> TrialList:
    """The session's finished trials, in order."""
    rows = service.trials(db=db, session_id=row.id)
    return TrialList(data=[TrialRead.model_validate(t) for t in rows], count=len(rows))


@router.get(
    "/sessions/{session_id}/trials/{index}/samples",
    response_model=TrialSamples,
    responses=ONE_OBJECT,
)
def get_trial_samples(
    row: SessionRowDep,
    db: SessionDep,
    index: Annotated[int, Path(ge=0, le=2**31 - 1)],
    max_points: Annotated[int, Query(ge=10, le=100_000)] = 2000,
) -> TrialSamples:
    """One trial's per-sample time series (columns and units in ``schema``)."""
    trial = service.get_trial_or_raise(db=db, session_id=row.id, index=index)
    return service.trial_samples(trial=trial, max_points=max_points)


@router.get("/sessions/{session_id}/events", response_model=EventList, responses=ONE_OBJECT)
def list_events(row: SessionRowDep, db: SessionDep) -> EventList:
    """What happened in the session: starts, control commands, safety trips."""
    rows = service.events(db=db, session_id=row.id)
    return EventList(data=[EventRead.model_validate(e) for e in rows], count=len(rows))


@router.post("/sessions/{session_id}/control", response_model=SessionControlRead, responses=CHANGE)
def control_session(
    body: ControlRequest,
    row: SessionRowDep,
    db: SessionDep,
    access: AccessDep,
    user: Clinician,
    response: Response,
) -> SessionControlRead:
    """Pause, resume, stop, e-stop or reset a session.

    After an e-stop, ``ack.commands`` holds every command read back from the plant after
    zeroing, and ``ack.zeroed_at`` (and header ``X-Commands-Zeroed-At``) the Unix time at
    which they were all zero; it is absent when they were not. An e-stop of a session that
    is queued or starting is latched (``ack.latched``), never refused.
    """
    site_id = session_site_id(db=db, session_id=row.id)
    authorize(
        db=db,
        access=access,
        action="write",
        site_id=site_id,
        object_type="session",
        object_id=row.id,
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
    if "zeroed_at" in ack:
        response.headers["X-Commands-Zeroed-At"] = repr(float(ack["zeroed_at"]))
    if "received_at" in ack:
        response.headers["X-Command-Received-At"] = repr(float(ack["received_at"]))
    read = service.session_read(row)
    return SessionControlRead(
        **read.model_dump(),
        ack=ControlAck(
            latched=bool(ack.get("latched", False)),
            commands=ack.get("commands"),
            zeroed_at=ack.get("zeroed_at"),
            received_at=ack.get("received_at"),
        ),
    )


@router.websocket("/sessions/{session_id}/live")
async def live_telemetry(websocket: WebSocket, session_id: int) -> None:
    """Telemetry frames (trial, phase, error, commands) at 10-25 Hz, newest first."""
    await live.serve(websocket, session_id)
