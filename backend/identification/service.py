"""Muscle models and recovery states: store what a station identified, hand it to the next."""

from __future__ import annotations

import io
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import and_, or_, select
from sqlalchemy.orm import Session

from backend.db import utcnow
from backend.identification.models import MuscleModel, RecoveryRecord
from sim.kinds import get_kind
from sim.station import WARM_START_CONTEXT_KEY

#: the session event that says what a session's learning started from (one per task)
WARM_START_EVENT = "ilc_warm_start"


def list_for_patient(*, db: Session, patient_id: int) -> list[MuscleModel]:
    stmt = select(MuscleModel).where(MuscleModel.patient_id == patient_id)
    return list(db.scalars(stmt.order_by(MuscleModel.fitted_at.desc(), MuscleModel.id.desc())))


def latest(*, db: Session, patient_id: int, muscle: str) -> MuscleModel | None:
    stmt = (
        select(MuscleModel)
        .where(MuscleModel.patient_id == patient_id, MuscleModel.muscle == muscle)
        .order_by(MuscleModel.fitted_at.desc(), MuscleModel.id.desc())
        .limit(1)
    )
    return db.scalar(stmt)


def record(
    *, db: Session, patient_id: int, session_id: int | None, model: dict[str, Any]
) -> MuscleModel:
    """Add a fitted model (``Station.identified_model``); the caller commits."""
    row = MuscleModel(
        patient_id=patient_id,
        muscle=str(model["muscle"]),
        params={k: float(v) for k, v in dict(model["params"]).items()},
        vaf=float(model["vaf_percent"]),
        excitation=str(model.get("excitation", "")),
        fitted_at=utcnow(),
        session_id=session_id,
    )
    db.add(row)
    return row


def save_recovery(
    *, db: Session, patient_id: int, kind: str, session_id: int | None, state: dict[str, Any]
) -> None:
    """Upsert the recovery state of ``patient_id`` on ``kind``; the caller commits."""
    row = db.scalar(
        select(RecoveryRecord).where(
            RecoveryRecord.patient_id == patient_id, RecoveryRecord.kind == kind
        )
    )
    if row is None:
        row = RecoveryRecord(patient_id=patient_id, kind=kind, state={})
        db.add(row)
    row.state = dict(state)
    row.updated_at = utcnow()
    row.session_id = session_id


def previous_learning(
    *, db: Session, patient_id: int, kind: str, exclude_session_id: int | None = None
) -> tuple[int, dict[str, np.ndarray]] | None:
    """The patient's last session of ``kind`` with learned controller memory, and that memory.

    The last started session that completed, or was interrupted after at least one trial,
    and stored its controllers' memory (``Station.get_state()`` after its last trial);
    ``exclude_session_id`` (the session being set up) is never its own predecessor.
    None when there is none. A station decides what of it carries over (the ILC warm start).
    """
    from backend.sessions.models import RehabSession

    stmt = select(RehabSession).where(
        RehabSession.patient_id == patient_id,
        RehabSession.kind == kind,
        RehabSession.controller_state.is_not(None),
        RehabSession.started_at.is_not(None),
        or_(
            RehabSession.status == "completed",
            and_(RehabSession.status == "interrupted", RehabSession.trials_done > 0),
        ),
    )
    if exclude_session_id is not None:
        stmt = stmt.where(RehabSession.id != exclude_session_id)
    row = db.scalar(stmt.order_by(RehabSession.started_at.desc(), RehabSession.id.desc()).limit(1))
    if row is None or not row.controller_state:
        return None
    with np.load(io.BytesIO(row.controller_state), allow_pickle=False) as npz:
        return row.id, {k: np.asarray(npz[k]) for k in npz.files}


def station_context(
    *,
    db: Session,
    patient_id: int,
    kind: str,
    now: datetime | None = None,
    session_id: int | None = None,
    warm_start: bool = False,
) -> dict[str, Any]:
    """What a station may use about the patient: recovery, per stimulated muscle the latest
    model with its age (``muscle_models``; ``muscle_model`` is the kind's first muscle's),
    for a simulated patient its virtual patient (``virtual_patient``), and the controllers'
    memory of the patient's last session of the kind (``ilc_memory``, with the session in
    ``ilc_memory_session_id``; see :func:`previous_learning`) that a learning station
    starts from when its protocol says so (``warm_start``: looked up only then).
    ``session_id`` is the session being set up."""
    context: dict[str, Any] = {}
    previous = (
        previous_learning(db=db, patient_id=patient_id, kind=kind, exclude_session_id=session_id)
        if warm_start
        else None
    )
    if previous is not None:
        context[f"{WARM_START_CONTEXT_KEY}_session_id"], context[WARM_START_CONTEXT_KEY] = previous
    models: dict[str, dict[str, Any]] = {}
    for muscle in get_kind(kind).muscles:
        model = latest(db=db, patient_id=patient_id, muscle=muscle)
        if model is None:
            continue
        fitted = model.fitted_at
        current = now or utcnow()
        if fitted.tzinfo is None and current.tzinfo is not None:
            current = current.replace(tzinfo=None)
        models[muscle] = {
            "params": dict(model.params),
            "vaf_percent": model.vaf,
            "age_days": (current - fitted).total_seconds() / 86400.0,
        }
    if models:
        context["muscle_models"] = models
    first = next(iter(get_kind(kind).muscles), None)
    if first in models:
        context["muscle_model"] = models[first]
    rec = db.scalar(
        select(RecoveryRecord).where(
            RecoveryRecord.patient_id == patient_id, RecoveryRecord.kind == kind
        )
    )
    if rec is not None:
        context["recovery"] = dict(rec.state)
    # a simulated patient's own virtual patient (preset, seed, overrides): the plant
    from backend.patients import service as patients_service
    from backend.patients.models import Patient

    patient = db.get(Patient, patient_id)
    record = patients_service.virtual_patient(patient) if patient is not None else None
    if record is not None:
        context["virtual_patient"] = record
    return context
