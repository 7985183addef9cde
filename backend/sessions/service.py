"""Session logic: create, read, control. The running part lives in ``backend.worker``."""

from __future__ import annotations

import json
from typing import Any

from fastapi import HTTPException, status
from pydantic import BaseModel, ValidationError
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from backend.config import get_settings
from backend.db import utcnow
from backend.patients import service as patients
from backend.sessions.models import ACTIVE_STATUSES, RehabSession, SessionEvent, Trial
from backend.sessions.schemas import (
    SessionCreate,
    SessionRead,
    TrialSamples,
    UnassistedSession,
    UnassistedTask,
)
from backend.worker import bus
from sim import samples as sample_codec
from sim.stations import PROTOCOLS

PROTOCOL_TITLES = {
    "planar_fes": "Planar reaching with FES of the triceps and ILC (paper 003, planar)",
    "exo3d_fes": "3-D reaching with FES of anterior deltoid and triceps (paper 003, 3-D)",
    "planar_hybrid": (
        "Planar paths on a five-bar robot, hybrid fuzzy position/force control (paper 001)"
    ),
}


def protocol_model(kind: str) -> type[BaseModel]:
    try:
        return PROTOCOLS[kind]
    except KeyError:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            [
                {
                    "loc": ["body", "kind"],
                    "type": "enum",
                    "msg": f"unknown station kind {kind!r}; known: {', '.join(sorted(PROTOCOLS))}",
                }
            ],
        ) from None


def validate_protocol(kind: str, protocol: dict[str, Any]) -> BaseModel:
    model = protocol_model(kind)
    try:
        # strict JSON validation: "12" is not a number, true is not 1
        validated = model.model_validate_json(json.dumps(protocol), strict=True)
    except ValidationError as exc:
        detail = [
            {"loc": ["body", "protocol", *err["loc"]], "msg": err["msg"], "type": err["type"]}
            for err in exc.errors(include_url=False, include_context=False, include_input=False)
        ]
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail) from None
    return validated


def session_read(row: RehabSession) -> SessionRead:
    viewer = (
        f"/viser/{row.id}/"
        if row.viewer_address and row.status in ("running", "paused", "estopped")
        else None
    )
    data = {c: getattr(row, c) for c in SessionRead.model_fields if c != "viewer_url"}
    return SessionRead(**data, viewer_url=viewer)


def get_or_raise(*, db: Session, session_id: int) -> RehabSession:
    row = db.get(RehabSession, session_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session {session_id} not found")
    return row


def create(*, db: Session, body: SessionCreate, created_by_id: int) -> RehabSession:
    patient = patients.get_or_raise(db=db, patient_id=body.patient_id)
    if patient.archived_at is not None:
        raise _conflict(f"patient {patient.id} is archived: no new sessions")
    protocol = validate_protocol(body.kind, body.protocol)
    protocol_json, clipped = clip_pulse_width(protocol.model_dump(mode="json"), patient)
    row = RehabSession(
        patient_id=body.patient_id,
        kind=body.kind,
        pacing=body.pacing,
        protocol=protocol_json,
        # a station may run more trials than the protocol's "trials" (identification,
        # unassisted); the session process corrects this once the station is built
        trials_total=int(getattr(protocol, "planned_trials", protocol.model_dump()["trials"])),
        created_by_id=created_by_id,
        status="queued",
    )
    db.add(row)
    db.flush()
    db.add(SessionEvent(session_id=row.id, kind="created", detail=f"{body.kind}, {body.pacing}"))
    if clipped:
        db.add(SessionEvent(session_id=row.id, kind="pulse_width_clipped", detail=clipped))
    db.commit()
    return row


def clip_pulse_width(protocol: dict[str, Any], patient: Any) -> tuple[dict[str, Any], str]:
    """Clip the protocol's ``max_pulse_width_us`` to the patient's limit (never above it)."""
    asked = protocol.get("max_pulse_width_us")
    limit = patient.max_pulse_width_us
    if asked is None or asked <= limit:
        return protocol, ""
    return {**protocol, "max_pulse_width_us": type(asked)(limit)}, (
        f"max_pulse_width_us {asked} clipped to the patient's limit {limit}"
    )


def list_for_patient(*, db: Session, patient_id: int) -> tuple[list[RehabSession], int]:
    stmt = select(RehabSession).where(RehabSession.patient_id == patient_id)
    rows = list(db.scalars(stmt.order_by(RehabSession.created_at.desc(), RehabSession.id.desc())))
    return rows, len(rows)


#: ``metrics["unassisted_block"]`` of an unassisted trial: 0 start of the session, 1 end.
_BLOCKS = {0.0: "start", 1.0: "end"}


def unassisted_tracking(*, db: Session, patient_id: int) -> list[UnassistedSession]:
    """Per session (oldest first), the unassisted tracking errors of its start and end blocks.

    Sessions without unassisted trials are left out; the sample blobs are not read.
    """
    stmt = (
        select(
            RehabSession.id,
            RehabSession.kind,
            RehabSession.status,
            RehabSession.created_at,
            Trial.error_unit,
            Trial.index,
            Trial.rms_error,
            Trial.metrics,
        )
        .join(Trial, Trial.session_id == RehabSession.id)
        .where(RehabSession.patient_id == patient_id, Trial.label == "unassisted")
        .order_by(RehabSession.created_at, RehabSession.id, Trial.index)
    )
    out: dict[int, UnassistedSession] = {}
    for sid, kind, state, created_at, unit, index, rms, metrics in db.execute(stmt):
        block = _BLOCKS.get(float(metrics.get("unassisted_block", -1.0)))
        if block is None:
            continue
        row = out.get(sid)
        if row is None:
            row = out[sid] = UnassistedSession(
                session_id=sid,
                kind=kind,
                status=state,
                created_at=created_at,
                error_unit=unit,
                start=[],
                end=[],
                start_mean=None,
                end_mean=None,
            )
        task = UnassistedTask(
            trial_index=index,
            angle_deg=metrics.get("task_angle_deg"),
            movement_s=metrics.get("task_movement_s"),
            rms_error=rms,
        )
        getattr(row, block).append(task)
    for row in out.values():
        row.start_mean = _mean_rms(row.start)
        row.end_mean = _mean_rms(row.end)
    return list(out.values())


def _mean_rms(tasks: list[UnassistedTask]) -> float | None:
    return sum(t.rms_error for t in tasks) / len(tasks) if tasks else None


def trials(*, db: Session, session_id: int) -> list[Trial]:
    return list(
        db.scalars(select(Trial).where(Trial.session_id == session_id).order_by(Trial.index))
    )


def get_trial_or_raise(*, db: Session, session_id: int, index: int) -> Trial:
    trial = db.scalar(select(Trial).where(Trial.session_id == session_id, Trial.index == index))
    if trial is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session {session_id} has no trial {index}")
    return trial


def trial_samples(*, trial: Trial, max_points: int) -> TrialSamples:
    """The stored time series, every ``stride``-th sample so at most ``max_points`` come back."""
    columns = sample_codec.decode(trial.samples)
    n = len(next(iter(columns.values()))) if columns else 0
    stride = max(1, -(-n // max_points))
    return TrialSamples(
        trial_id=trial.id,
        index=trial.index,
        schema_=trial.sample_schema,
        n_samples=n,
        stride=stride,
        columns={k: [float(x) for x in v[::stride]] for k, v in columns.items()},
    )


def events(*, db: Session, session_id: int) -> list[SessionEvent]:
    return list(
        db.scalars(
            select(SessionEvent)
            .where(SessionEvent.session_id == session_id)
            .order_by(SessionEvent.id)
        )
    )


def count_trials(*, db: Session, session_id: int) -> int:
    return (
        db.scalar(select(func.count()).select_from(Trial).where(Trial.session_id == session_id))
        or 0
    )


def _conflict(msg: str) -> HTTPException:
    return HTTPException(status.HTTP_409_CONFLICT, msg)


def _set_status_if(*, db: Session, row: RehabSession, expected: str, **values: Any) -> bool:
    result = db.execute(
        update(RehabSession)
        .where(RehabSession.id == row.id, RehabSession.status == expected)
        .values(**values)
    )
    db.commit()
    db.refresh(row)
    return bool(getattr(result, "rowcount", 0) == 1)


def control(
    *, db: Session, row: RehabSession, command: str, user_id: int
) -> tuple[RehabSession, bus.Ack]:
    """Apply a control command; the running process decides for running sessions.

    Returns the session and the session process's acknowledgement (empty when no
    process was involved); an e-stop's ack carries ``zeroed_at`` (Unix time).
    """
    from backend.worker.tasks import enqueue_session

    if row.status == "queued":
        if command == "stop" and _set_status_if(
            db=db, row=row, expected="queued", status="stopped", finished_at=utcnow()
        ):
            db.add(SessionEvent(session_id=row.id, kind="stop", detail="stopped before it started"))
            db.commit()
            return row, {}
        if row.status == "queued":
            raise _conflict(
                f"cannot {command} a queued session: it has not started yet (only stop fits)"
            )
    if row.status == "interrupted":
        if command == "resume" and _set_status_if(
            db=db,
            row=row,
            expected="interrupted",
            status="queued",
            detail=None,
            worker_id=None,
            lease_until=None,
        ):
            db.add(
                SessionEvent(
                    session_id=row.id,
                    kind="resume",
                    detail=f"continues from trial {row.trials_done + 1}",
                )
            )
            db.commit()
            enqueue_session(row.id)
            return row, {}
        if command == "stop" and _set_status_if(
            db=db, row=row, expected="interrupted", status="stopped", finished_at=utcnow()
        ):
            return row, {}
        raise _conflict(f"cannot {command} an interrupted session (resume or stop fit)")
    if row.status not in ACTIVE_STATUSES:
        raise _conflict(f"cannot {command} a session that is {row.status}: it has ended")
    settings = get_settings()
    try:
        ack = bus.send_control(
            session_id=row.id,
            control_address=row.control_address,
            redis_url=settings.redis_url,
            command=command,
        )
    except bus.BusError as exc:
        raise HTTPException(
            status.HTTP_503_SERVICE_UNAVAILABLE, f"session process not reachable: {exc}"
        ) from exc
    if not ack.get("ok"):
        raise _conflict(str(ack.get("error", "command refused")))
    db.refresh(row)
    return row, ack
