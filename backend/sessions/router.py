"""Session routes: create, read, trials, events, control and the live telemetry socket."""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Annotated, Any

from fastapi import (
    APIRouter,
    Depends,
    Path,
    Query,
    Response,
    WebSocket,
    WebSocketDisconnect,
    status,
)
from fastapi.concurrency import run_in_threadpool

from backend.audit import service as audit
from backend.config import get_settings
from backend.db import get_sessionmaker
from backend.deps import (
    AccessDep,
    Clinician,
    CurrentUser,
    SessionDep,
    authorize,
    session_site_id,
    session_socket_target,
)
from backend.patients.router import PatientDep, patient_for
from backend.sessions import service
from backend.sessions.models import ACTIVE_STATUSES, RehabSession
from backend.sessions.schemas import (
    ControlRequest,
    EventList,
    EventRead,
    ProtocolCatalog,
    ProtocolInfo,
    SessionCreate,
    SessionList,
    SessionRead,
    TrialList,
    TrialRead,
    TrialSamples,
    UnassistedList,
)
from backend.worker import bus
from sim.stations import PROTOCOLS

router = APIRouter(tags=["sessions"])


def valid_session(
    session_id: Annotated[int, Path(ge=1, le=2**31 - 1)], db: SessionDep, access: AccessDep
) -> RehabSession:
    """A session the user may read: sessions follow their patient's site (404 otherwise)."""
    row = service.get_or_raise(db=db, session_id=session_id)
    authorize(
        db=db,
        access=access,
        action="read",
        site_id=session_site_id(db=db, session_id=row.id),
        object_type="session",
        object_id=session_id,
    )
    return row


SessionRowDep = Annotated[RehabSession, Depends(valid_session)]


@router.get("/protocols", response_model=ProtocolCatalog)
def list_protocols(_user: CurrentUser) -> ProtocolCatalog:
    """Station kinds and the JSON schema (with defaults) of each one's protocol."""
    return ProtocolCatalog(
        data=[
            ProtocolInfo(
                kind=kind,
                title=service.PROTOCOL_TITLES.get(kind, kind),
                json_schema=model.model_json_schema(),
                defaults=model().model_dump(mode="json"),
            )
            for kind, model in sorted(PROTOCOLS.items())
        ]
    )


@router.post("/sessions", response_model=SessionRead, status_code=status.HTTP_201_CREATED)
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


@router.get("/sessions/{session_id}", response_model=SessionRead)
def get_session(row: SessionRowDep) -> SessionRead:
    """Status, progress and the viewer address of one session."""
    return service.session_read(row)


@router.get("/patients/{patient_id}/sessions", response_model=SessionList)
def list_patient_sessions(patient: PatientDep, db: SessionDep) -> SessionList:
    """A patient's sessions, newest first."""
    rows, count = service.list_for_patient(db=db, patient_id=patient.id)
    return SessionList(data=[service.session_read(r) for r in rows], count=count)


@router.get("/patients/{patient_id}/unassisted-tracking", response_model=UnassistedList)
def list_unassisted_tracking(patient: PatientDep, db: SessionDep) -> UnassistedList:
    """Unassisted tracking errors at the start and end of each of the patient's sessions."""
    rows = service.unassisted_tracking(db=db, patient_id=patient.id)
    return UnassistedList(data=rows, count=len(rows))


@router.get("/sessions/{session_id}/trials", response_model=TrialList)
def list_trials(row: SessionRowDep, db: SessionDep) -> TrialList:
    """The session's finished trials, in order."""
    rows = service.trials(db=db, session_id=row.id)
    return TrialList(data=[TrialRead.model_validate(t) for t in rows], count=len(rows))


@router.get("/sessions/{session_id}/trials/{index}/samples", response_model=TrialSamples)
def get_trial_samples(
    row: SessionRowDep,
    db: SessionDep,
    index: Annotated[int, Path(ge=0, le=2**31 - 1)],
    max_points: Annotated[int, Query(ge=10, le=100_000)] = 2000,
) -> TrialSamples:
    """One trial's per-sample time series (columns and units in ``schema``)."""
    trial = service.get_trial_or_raise(db=db, session_id=row.id, index=index)
    return service.trial_samples(trial=trial, max_points=max_points)


@router.get("/sessions/{session_id}/events", response_model=EventList)
def list_events(row: SessionRowDep, db: SessionDep) -> EventList:
    """What happened in the session: starts, control commands, safety trips."""
    rows = service.events(db=db, session_id=row.id)
    return EventList(data=[EventRead.model_validate(e) for e in rows], count=len(rows))


@router.post("/sessions/{session_id}/control", response_model=SessionRead)
def control_session(
    body: ControlRequest,
    row: SessionRowDep,
    db: SessionDep,
    access: AccessDep,
    user: Clinician,
    response: Response,
) -> SessionRead:
    """Pause, resume, stop, e-stop or reset a session.

    After an e-stop, header ``X-Commands-Zeroed-At`` gives the Unix time at which the
    session process had zeroed every stimulation and motor command.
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
        response.headers["X-Command-Received-At"] = repr(float(ack["received_at"]))
    return service.session_read(row)


def _load(session_id: int) -> dict[str, Any] | None:
    with get_sessionmaker()() as db:
        row = db.get(RehabSession, session_id)
        if row is None:
            return None
        return {
            "status": row.status,
            "trials_done": row.trials_done,
            "control_address": row.control_address,
        }


@router.websocket("/sessions/{session_id}/live")
async def live(websocket: WebSocket, session_id: int) -> None:
    """Telemetry frames (trial, phase, error, commands) at 10-25 Hz, newest first."""
    info = await session_socket_target(websocket, session_id, _load, "session not found")
    if info is None:
        return
    await websocket.accept()
    settings = get_settings()
    latest: dict[str, Any] = {}
    fresh = asyncio.Event()

    async def pump() -> None:
        while True:
            info = await run_in_threadpool(_load, session_id)
            if info is None:
                return
            latest["status"] = {
                "type": "status",
                "status": info["status"],
                "trials_done": info["trials_done"],
            }
            fresh.set()
            if info["status"] not in ACTIVE_STATUSES:
                return
            if info["status"] != "queued" and (info["control_address"] or settings.redis_url):
                async for frame in bus.telemetry(
                    session_id=session_id,
                    control_address=info["control_address"],
                    redis_url=settings.redis_url,
                ):
                    if frame.get("type") == "idle":
                        break
                    latest["frame"] = frame
                    fresh.set()
            await asyncio.sleep(1.0)

    pump_task = asyncio.create_task(pump())
    try:
        while True:
            try:
                await asyncio.wait_for(fresh.wait(), timeout=5.0)
            except TimeoutError:
                if pump_task.done():
                    break
                continue
            fresh.clear()
            for key in ("status", "frame"):
                msg = latest.pop(key, None)
                if msg is not None:
                    await websocket.send_text(json.dumps(msg))
            if pump_task.done() and not latest:
                break
            await asyncio.sleep(1 / 25)  # at most 25 messages per second per client
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        pump_task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await pump_task
        with contextlib.suppress(RuntimeError):
            await websocket.close()
