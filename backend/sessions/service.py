"""Session logic: create, read, control. The running part lives in ``backend.worker``."""

from __future__ import annotations

import json
from typing import Any

from pydantic import BaseModel, ValidationError
from sqlalchemy import Row, func, select
from sqlalchemy.orm import Session

from backend.config import get_settings
from backend.db import utcnow
from backend.errors import Conflict, Invalid, NotFound, Unavailable, unprocessable
from backend.identification import service as identification
from backend.observability import request_note
from backend.patients import service as patients
from backend.sessions import lifecycle
from backend.sessions.models import RehabSession, SessionEvent, Trial
from backend.sessions.schemas import (
    ProtocolInfo,
    QuantityInfo,
    SampleColumnInfo,
    SessionCreate,
    SessionRead,
    TrialSamples,
    UnassistedSession,
    UnassistedTask,
    UnassistedTaskInfo,
)
from backend.worker import bus
from sim import samples as sample_codec
from sim.kinds import Quantity, StationKind, kinds


def station_kind(kind: str) -> StationKind:
    """The registered kind ``kind``, or a 422 on ``body.kind`` naming the known ones."""
    known = kinds()
    if kind not in known:
        raise unprocessable(
            "body",
            "kind",
            msg=f"unknown station kind {kind!r}; known: {', '.join(sorted(known))}",
            type_="enum",
        )
    return known[kind]


def protocol_model(kind: str) -> type[BaseModel]:
    return station_kind(kind).protocol


def validate_protocol(kind: str, protocol: dict[str, Any]) -> BaseModel:
    model = protocol_model(kind)
    try:
        # strict JSON validation: "12" is not a number, true is not 1
        validated = model.model_validate_json(json.dumps(protocol), strict=True)
    except ValidationError as exc:
        raise Invalid(
            [
                {"loc": ["body", "protocol", *err["loc"]], "msg": err["msg"], "type": err["type"]}
                for err in exc.errors(include_url=False, include_context=False, include_input=False)
            ]
        ) from None
    return validated


def session_read(row: RehabSession | Row[Any]) -> SessionRead:
    """The API's view of a session: of its ORM row, or of a row of the same columns
    (``backend.sessions.deps``: the state read selects only what this reads)."""
    viewer = (
        f"/viser/{row.id}/"
        if row.viewer_address and row.status in lifecycle.LIVE_STATUSES
        else None
    )
    data = {
        c: getattr(row, c) for c in SessionRead.model_fields if c not in ("viewer_url", "active")
    }
    return SessionRead(**data, viewer_url=viewer, active=row.status in lifecycle.ACTIVE_STATUSES)


def kind_info(kind: StationKind) -> ProtocolInfo:
    """What the API says of a station kind: its protocol schema and its declarations."""

    def rows(quantities: tuple[Quantity, ...]) -> list[QuantityInfo]:
        return [
            QuantityInfo(name=q.name, unit=q.unit, label=q.label, meaning=q.meaning, role=q.role)
            for q in quantities
        ]

    return ProtocolInfo(
        kind=kind.name,
        title=kind.title,
        json_schema=kind.protocol.model_json_schema(),
        defaults=kind.protocol().model_dump(mode="json"),
        error_unit=kind.error_unit,
        metrics=rows(kind.metrics),
        commands=rows(kind.commands),
        telemetry=rows(kind.telemetry),
        samples=[
            SampleColumnInfo(name=name, unit=unit, meaning=meaning)
            for name, (unit, meaning) in kind.samples.items()
        ],
        unassisted_tasks=[
            UnassistedTaskInfo(task=k, title=t) for k, t in kind.unassisted_tasks.items()
        ],
        muscles=list(kind.muscles),
    )


def get_or_raise(*, db: Session, session_id: int) -> RehabSession:
    row = db.get(RehabSession, session_id)
    if row is None:
        raise NotFound(f"session {session_id} not found")
    return row


def create(*, db: Session, body: SessionCreate, created_by_id: int) -> RehabSession:
    patient = patients.get_or_raise(db=db, patient_id=body.patient_id)
    if patient.archived_at is not None:
        raise _conflict(f"patient {patient.id} is archived: no new sessions")
    kind = station_kind(body.kind)
    protocol = validate_protocol(body.kind, body.protocol)
    protocol_json, clipped = clip_pulse_width(protocol.model_dump(mode="json"), patient)
    # the kind's plan: identification and unassisted trials around the assisted ones (the
    # session process plans again when it starts, in case a stored model went out of date)
    context = identification.station_context(db=db, patient_id=patient.id, kind=body.kind)
    row = RehabSession(
        patient_id=body.patient_id,
        kind=body.kind,
        pacing=body.pacing,
        protocol=protocol_json,
        trials_total=len(kind.planned(protocol_json, context)),
        created_by_id=created_by_id,
        status=lifecycle.STATUSES[0],
    )
    db.add(row)
    db.flush()
    detail = f"{body.kind}, {body.pacing}{request_note()}"  # the id ties it to the logs
    db.add(SessionEvent(session_id=row.id, kind="created", detail=detail))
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
            Trial.block,
            Trial.task,
        )
        .join(Trial, Trial.session_id == RehabSession.id)
        .where(
            RehabSession.patient_id == patient_id,
            Trial.label == "unassisted",
            Trial.block.in_(("start", "end")),
        )
        .order_by(RehabSession.created_at, RehabSession.id, Trial.index)
    )
    registered = kinds()
    out: dict[int, UnassistedSession] = {}
    for sid, kind, state, created_at, unit, index, rms, block, task_key in db.execute(stmt):
        titles = registered[kind].unassisted_tasks if kind in registered else {}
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
            trial_index=index, task=task_key, title=titles.get(task_key, task_key), rms_error=rms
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
        raise NotFound(f"session {session_id} has no trial {index}")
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


def _conflict(msg: str) -> Conflict:
    return Conflict(msg)


def control(
    *, db: Session, row: RehabSession, command: str, user_id: int
) -> tuple[RehabSession, bus.Ack]:
    """Apply a control command; the running process decides for running sessions.

    Returns the session and the session process's acknowledgement (empty when no
    process was involved); an e-stop's ack carries ``zeroed_at`` (Unix time).
    """
    from backend.worker.tasks import enqueue_session

    if row.status == "queued":
        # an e-stop before the start is never refused: the session ends without moving
        if command in ("stop", "estop") and lifecycle.transition(
            db=db,
            session_id=row.id,
            event="stop",
            only_from=("queued",),
            values={"finished_at": utcnow()},
            note="e-stop before the start" if command == "estop" else "stopped before it started",
            event_kind=command,
        ):
            db.refresh(row)
            return row, {"ok": True, "status": "stopped", "latched": True}
        db.refresh(row)
        if row.status == "queued":
            raise _conflict(
                f"cannot {command} a queued session: it has not started yet (stop fits)"
            )
    if row.status == "starting":
        # its process does not take commands yet: the row holds the command, and the
        # process honours it when it comes up (it begins held, or does not begin)
        event: lifecycle.Event = "estop" if command == "estop" else "stop"
        if command in ("stop", "estop") and lifecycle.transition(
            db=db,
            session_id=row.id,
            event=event,
            only_from=("starting",),
            values={"finished_at": utcnow()} if command == "stop" else None,
            note=(
                "e-stop while starting: latched, the session begins held"
                if command == "estop"
                else "stopped while starting"
            ),
            event_kind=command,
        ):
            db.refresh(row)
            return row, {"ok": True, "status": row.status, "latched": True}
        db.refresh(row)
        if row.status == "starting":
            raise _conflict(f"cannot {command} a session that is starting (e-stop or stop fit)")
    if row.status == "interrupted":
        if command == "resume" and lifecycle.transition(
            db=db,
            session_id=row.id,
            event="requeue",
            values={"detail": None, "worker_id": None, "lease_until": None},
            note=f"continues from trial {row.trials_done + 1}",
            event_kind="resume",
        ):
            db.refresh(row)
            enqueue_session(row.id)
            return row, {}
        if command == "stop" and lifecycle.transition(
            db=db,
            session_id=row.id,
            event="stop",
            only_from=("interrupted",),
            values={"finished_at": utcnow()},
        ):
            db.refresh(row)
            return row, {}
        raise _conflict(f"cannot {command} an interrupted session (resume or stop fit)")
    if row.status not in lifecycle.ACTIVE_STATUSES:
        raise _conflict(f"cannot {command} a session that is {row.status}: it has ended")
    settings = get_settings()
    try:
        ack = bus.send_control(
            session_id=row.id,
            control_address=row.control_address,
            redis_url=settings.redis_url,
            command=command,
            secret=row.control_secret,
            user_id=user_id,
        )
    except bus.BusError as exc:
        raise Unavailable(f"session process not reachable: {exc}") from exc
    if not ack.get("ok"):
        raise _conflict(str(ack.get("error", "command refused")))
    db.refresh(row)
    return row, ack
