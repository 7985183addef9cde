"""Study logic: create (cohort, randomisation, first sessions), progress, control, and the
chain that runs a patient's sessions in order on the existing queue.

Execution: every study patient has at most one active session. When it completes, the
worker that ran it creates and enqueues the next one (:func:`advance`); the lease reaper
(``backend.worker.lease.Reaper``) calls :func:`reap` on every pass, which does the same
for any chain the worker did not extend (it died after the session completed) and puts
the study's interrupted sessions back in the queue. The database is the source of
truth: ``study_session``'s unique (study, patient, number) lets only one of two racing
writers create session k + 1.
"""

from __future__ import annotations

import logging
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from backend.audit import service as audit
from backend.auth.models import User
from backend.db import utcnow
from backend.errors import Conflict, NotFound, unprocessable
from backend.patients.models import Patient
from backend.patients.schemas import check_population
from backend.sessions import lifecycle
from backend.sessions import service as sessions
from backend.sessions.models import RehabSession, SessionEvent
from backend.sites.models import Site
from backend.studies.models import Study, StudyPatient, StudySession
from backend.studies.schemas import (
    StudyArm,
    StudyCreate,
    StudyPatientRead,
    StudyProgress,
    StudyRead,
)

log = logging.getLogger(__name__)

#: outcome measures every kind with unassisted tracking and a voluntary capacity offers
BUILTIN_OUTCOMES = ("unassisted_error", "fmaue", "arat")
#: an interrupted study session is put back in the queue at most this many times
MAX_REQUEUES = 3
#: Huey priority of a study session (higher runs first; live sessions have
#: backend.worker.queue.LIVE_PRIORITY)
STUDY_PRIORITY = -10


def available_outcomes(kind: str) -> set[str]:
    k = sessions.station_kind(kind)
    out = {m.name for m in k.metrics}
    if k.unassisted_tasks:
        out.add("unassisted_error")
    if "voluntary_capacity" in out:
        out |= {"fmaue", "arat"}
    return out


def _check(body: StudyCreate) -> None:
    names = [a.name for a in body.arms]
    if len(set(names)) != len(names):
        raise unprocessable("body", "arms", msg="arm names must be unique")
    offered: set[str] | None = None
    for i, arm in enumerate(body.arms):
        try:
            sessions.station_kind(arm.kind)
        except Exception:
            raise unprocessable(
                "body", "arms", str(i), "kind", msg=f"unknown station kind {arm.kind!r}"
            ) from None
        protocol = sessions.validate_protocol(arm.kind, arm.protocol).model_dump(mode="json")
        if "unassisted_error" in body.outcomes and not protocol.get("unassisted_tracking"):
            raise unprocessable(
                "body",
                "arms",
                str(i),
                "protocol",
                "unassisted_tracking",
                msg="the unassisted_error outcome needs unassisted_tracking true in every arm",
            )
        kind_out = available_outcomes(arm.kind)
        offered = kind_out if offered is None else offered & kind_out
    missing = [o for o in body.outcomes if o not in (offered or set())]
    if missing or len(set(body.outcomes)) != len(body.outcomes):
        raise unprocessable(
            "body",
            "outcomes",
            msg=f"unknown or repeated outcomes {missing or body.outcomes}; every arm offers: "
            f"{', '.join(sorted(offered or set()))}",
        )
    try:
        check_population(body.population.preset, body.population.seed, body.population.overrides)
    except ValueError as exc:
        raise unprocessable("body", "population", "overrides", msg=str(exc)) from None


def patient_seeds(seed: int, n: int) -> list[int]:
    """The population seed of each of the study's ``n`` patients (distinct, from ``seed``)."""
    rng = np.random.default_rng([int(seed), 16, 1])
    out: list[int] = []
    while len(out) < n:
        s = int(rng.integers(0, 2**31 - 1))
        if s not in out:
            out.append(s)
    return out


def randomise(seed: int, n: int, n_arms: int) -> list[int]:
    """Arm of each patient: a seeded permutation of a balanced list (sizes differ by <= 1)."""
    rng = np.random.default_rng([int(seed), 16, 2])
    return [int(a) for a in rng.permutation([i % n_arms for i in range(n)])]


def create(*, db: Session, body: StudyCreate, site_id: int, by: User) -> Study:
    _check(body)
    if db.get(Site, site_id) is None:
        raise NotFound(f"site {site_id} not found")
    arms = [
        {
            "name": a.name,
            "kind": a.kind,
            "protocol": sessions.validate_protocol(a.kind, a.protocol).model_dump(mode="json"),
        }
        for a in body.arms
    ]
    study = Study(
        name=body.name,
        site_id=site_id,
        created_by_id=by.id,
        population_preset=body.population.preset,
        population_overrides=dict(body.population.overrides),
        seed=body.population.seed,
        n_patients=body.n_patients,
        arms=arms,
        sessions_per_patient=body.sessions_per_patient,
        outcomes=list(body.outcomes),
        status="running",
    )
    db.add(study)
    db.flush()
    from sim.population import draw

    seeds = patient_seeds(study.seed, study.n_patients)
    allocation = randomise(study.seed, study.n_patients, len(arms))
    for number, (pseed, arm) in enumerate(zip(seeds, allocation, strict=True), start=1):
        drawn = draw(study.population_preset, pseed, study.population_overrides)
        limb = drawn.arm()
        patient = Patient(
            site_id=site_id,
            code=f"STUDY{study.id}-{number:03d}",
            affected_side="left",
            height_m=round(drawn.height_m, 3),
            mass_kg=round(drawn.mass_kg, 1),
            upper_arm_length_m=round(limb.upper_arm_length_m, 4),
            forearm_length_m=round(limb.forearm_length_m, 4),
            hand_length_m=round(limb.hand_length_m, 4),
            notes=f"[simulated] virtual patient {number} of study {study.id}",
            population_preset=study.population_preset,
            population_seed=pseed,
            population_overrides=dict(study.population_overrides),
            study_id=study.id,
            created_by_id=by.id,
        )
        db.add(patient)
        db.flush()
        db.add(StudyPatient(study_id=study.id, patient_id=patient.id, number=number, arm=arm))
    db.flush()
    audit.commit_with(
        db=db,
        action="create",
        object_type="study",
        object_id=study.id,
        user=by,
        site_id=site_id,
        new={
            "name": study.name,
            "seed": study.seed,
            "n_patients": study.n_patients,
            "arms": arms,
            "sessions_per_patient": study.sessions_per_patient,
            "outcomes": study.outcomes,
            "allocation": allocation,
        },
    )
    for sp in _patients(db=db, study_id=study.id):
        _start_next(db=db, study=study, sp=sp, number=1, by_id=by.id)
    return study


def _patients(*, db: Session, study_id: int) -> list[StudyPatient]:
    return list(
        db.scalars(
            select(StudyPatient)
            .where(StudyPatient.study_id == study_id)
            .order_by(StudyPatient.number)
        )
    )


def enqueue(session_id: int) -> None:
    """Put a study session in the queue below every live session's task."""
    from backend.worker.queue import huey
    from backend.worker.tasks import run_session

    # SqliteHuey and PriorityRedisHuey (backend.worker.queue) both order by priority
    huey.enqueue(run_session.s(session_id, priority=STUDY_PRIORITY))


def _start_next(
    *, db: Session, study: Study, sp: StudyPatient, number: int, by_id: int | None
) -> int | None:
    """Create and enqueue session ``number`` of a study patient; None if another writer did."""
    arm = study.arms[sp.arm]
    try:
        row = _session_row(db=db, patient_id=sp.patient_id, arm=arm, by_id=by_id)
        db.add(
            StudySession(
                study_id=study.id, patient_id=sp.patient_id, number=number, session_id=row.id
            )
        )
        db.add(
            SessionEvent(
                session_id=row.id,
                kind="study",
                detail=f"study {study.id}, patient {sp.number}, arm {arm['name']}, "
                f"session {number} of {study.sessions_per_patient}",
            )
        )
        db.commit()
    except IntegrityError:
        db.rollback()
        return None
    enqueue(row.id)
    return row.id


def _session_row(
    *, db: Session, patient_id: int, arm: dict[str, Any], by_id: int | None
) -> RehabSession:
    """A queued batch session of the arm's protocol, as ``sessions.create`` makes one, but
    in the caller's transaction (committed with its ``study_session`` row, or not at all)."""
    from backend.identification import service as identification

    patient = db.get(Patient, patient_id)
    assert patient is not None
    kind = sessions.station_kind(arm["kind"])
    protocol = sessions.validate_protocol(arm["kind"], arm["protocol"])
    protocol_json, clipped = sessions.clip_pulse_width(protocol.model_dump(mode="json"), patient)
    context = identification.station_context(db=db, patient_id=patient_id, kind=arm["kind"])
    row = RehabSession(
        patient_id=patient_id,
        kind=arm["kind"],
        pacing="batch",
        protocol=protocol_json,
        trials_total=len(kind.planned(protocol_json, context)),
        created_by_id=by_id,
        status=lifecycle.STATUSES[0],
    )
    db.add(row)
    db.flush()
    db.add(SessionEvent(session_id=row.id, kind="created", detail=f"{arm['kind']}, batch"))
    if clipped:
        db.add(SessionEvent(session_id=row.id, kind="pulse_width_clipped", detail=clipped))
    return row


def study_of_session(*, db: Session, session_id: int) -> StudySession | None:
    return db.scalar(select(StudySession).where(StudySession.session_id == session_id))


def is_study_session(session_id: int) -> bool:
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        return study_of_session(db=db, session_id=session_id) is not None


def study_status(*, db: Session, session_id: int) -> str | None:
    return db.scalar(
        select(Study.status)
        .join(StudySession, StudySession.study_id == Study.id)
        .where(StudySession.session_id == session_id)
    )


def _chains(*, db: Session, study_id: int) -> list[tuple[StudyPatient, int, str, int]]:
    """Per study patient: (row, last session number, its status, its session id)."""
    last = (
        select(StudySession.patient_id, func.max(StudySession.number).label("n"))
        .where(StudySession.study_id == study_id)
        .group_by(StudySession.patient_id)
        .subquery()
    )
    rows = db.execute(
        select(StudyPatient, StudySession.number, RehabSession.status, RehabSession.id)
        .join(last, last.c.patient_id == StudyPatient.patient_id)
        .join(
            StudySession,
            (StudySession.patient_id == last.c.patient_id) & (StudySession.number == last.c.n),
        )
        .join(RehabSession, RehabSession.id == StudySession.session_id)
        .where(StudyPatient.study_id == study_id)
        .order_by(StudyPatient.number)
    ).all()
    return [(r[0], int(r[1]), str(r[2]), int(r[3])) for r in rows]


def advance(*, db: Session, study_id: int) -> list[int]:
    """Start the next session of every patient whose last one completed; end the study when
    every chain is over. Returns the sessions started. Idempotent (safe to race)."""
    study = db.get(Study, study_id)
    if study is None or study.status != "running":
        return []
    started: list[int] = []
    over = 0
    for sp, number, status, _sid in _chains(db=db, study_id=study_id):
        if status == "completed" and number < study.sessions_per_patient:
            sid = _start_next(db=db, study=study, sp=sp, number=number + 1, by_id=None)
            if sid is not None:
                started.append(sid)
        elif status in ("completed", "failed", "stopped"):
            over += 1
    if over == study.n_patients and not started:
        db.refresh(study)
        if study.status == "running":
            study.status = "completed"
            study.finished_at = utcnow()
            audit.commit_with(
                db=db,
                action="update",
                object_type="study",
                object_id=study.id,
                site_id=study.site_id,
                user_email="system",
                new={"status": "completed"},
                detail="every patient's sessions are over",
            )
    return started


def after_session(session_id: int) -> None:
    """Called by the worker when a study session's task returns: chain the next one."""
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        link = study_of_session(db=db, session_id=session_id)
        if link is not None:
            advance(db=db, study_id=link.study_id)


def requeue_interrupted(*, db: Session, study_id: int) -> list[int]:
    """Put a running study's interrupted sessions back in the queue (at most MAX_REQUEUES)."""
    rows = db.execute(
        select(RehabSession.id, RehabSession.trials_done)
        .join(StudySession, StudySession.session_id == RehabSession.id)
        .where(StudySession.study_id == study_id, RehabSession.status == "interrupted")
    ).all()
    again: list[int] = []
    for sid, done in rows:
        tries = db.scalar(
            select(func.count())
            .select_from(SessionEvent)
            .where(SessionEvent.session_id == sid, SessionEvent.kind == "study_requeue")
        )
        if (tries or 0) >= MAX_REQUEUES:
            continue
        if lifecycle.transition(
            db=db,
            session_id=sid,
            event="requeue",
            values={"detail": None, "worker_id": None, "lease_until": None},
            note=f"study session interrupted: continues from trial {done + 1}",
            event_kind="study_requeue",
        ):
            enqueue(sid)
            again.append(sid)
    return again


def reap(*, db: Session) -> None:
    """One reaper pass over the running studies (the database is the source of truth)."""
    for study_id in db.scalars(select(Study.id).where(Study.status == "running")).all():
        again = requeue_interrupted(db=db, study_id=study_id)
        if again:
            log.warning("study %s: interrupted sessions %s enqueued again", study_id, again)
        advance(db=db, study_id=study_id)


# ------------------------------------------------------------------ read and control


def get_or_raise(*, db: Session, study_id: int) -> Study:
    study = db.get(Study, study_id)
    if study is None:
        raise NotFound(f"study {study_id} not found")
    return study


def progress(*, db: Session, study: Study) -> StudyProgress:
    counts = dict(
        db.execute(
            select(RehabSession.status, func.count())
            .join(StudySession, StudySession.session_id == RehabSession.id)
            .where(StudySession.study_id == study.id)
            .group_by(RehabSession.status)
        ).all()
    )
    total = study.n_patients * study.sessions_per_patient
    done = int(counts.get("completed", 0))
    active = sum(int(counts.get(s, 0)) for s in lifecycle.ACTIVE_STATUSES)
    failed = sum(int(counts.get(s, 0)) for s in ("failed", "stopped", "interrupted"))
    first, last = db.execute(
        select(func.min(RehabSession.started_at), func.max(RehabSession.finished_at))
        .join(StudySession, StudySession.session_id == RehabSession.id)
        .where(StudySession.study_id == study.id)
    ).one()
    rate = eta = None
    if done and first is not None:
        end: datetime = (
            study.finished_at or (last if study.status != "running" else None) or utcnow()
        )
        if end.tzinfo is None or first.tzinfo is None:
            end, first = end.replace(tzinfo=None), first.replace(tzinfo=None)
        elapsed = (end - first).total_seconds()
        if elapsed > 0:
            rate = done / elapsed
            eta = (total - done) / rate if study.status in ("running", "paused") else 0.0
    return StudyProgress(
        sessions_total=total,
        sessions_done=done,
        sessions_active=active,
        sessions_failed=failed,
        rate_sessions_per_s=rate,
        eta_s=eta,
    )


def read(*, db: Session, study: Study) -> StudyRead:
    done_by_patient = dict(
        db.execute(
            select(StudySession.patient_id, func.count())
            .join(RehabSession, RehabSession.id == StudySession.session_id)
            .where(StudySession.study_id == study.id, RehabSession.status == "completed")
            .group_by(StudySession.patient_id)
        ).all()
    )
    patients = [
        StudyPatientRead(
            patient_id=sp.patient_id,
            number=sp.number,
            arm=study.arms[sp.arm]["name"],
            sessions_done=int(done_by_patient.get(sp.patient_id, 0)),
        )
        for sp in _patients(db=db, study_id=study.id)
    ]
    return StudyRead(
        id=study.id,
        name=study.name,
        site_id=study.site_id,
        status=study.status,  # type: ignore[arg-type]
        population_preset=study.population_preset,
        population_overrides=dict(study.population_overrides or {}),
        seed=study.seed,
        n_patients=study.n_patients,
        arms=[StudyArm(**a) for a in study.arms],
        sessions_per_patient=study.sessions_per_patient,
        outcomes=list(study.outcomes),
        created_at=study.created_at,
        finished_at=study.finished_at,
        progress=progress(db=db, study=study),
        patients=patients,
    )


def list_(*, db: Session, site_ids: frozenset[int] | None) -> list[Study]:
    stmt = select(Study)
    if site_ids is not None:
        stmt = stmt.where(Study.site_id.in_(site_ids))
    return list(db.scalars(stmt.order_by(Study.id.desc()).limit(200)))


def _sessions_in(*, db: Session, study_id: int, statuses: tuple[str, ...]) -> list[RehabSession]:
    return list(
        db.scalars(
            select(RehabSession)
            .join(StudySession, StudySession.session_id == RehabSession.id)
            .where(StudySession.study_id == study_id, RehabSession.status.in_(statuses))
            .order_by(RehabSession.id)
        )
    )


def control(*, db: Session, study: Study, command: str, by: User) -> Study:
    """pause: no new session starts (queued ones wait, running ones finish); resume: the
    queue gets the waiting ones back; cancel: queued sessions stop, running ones are
    stopped through their session process, and the study ends."""
    before = study.status
    allowed = {"pause": ("running",), "resume": ("paused",), "cancel": ("running", "paused")}
    if study.status not in allowed[command]:
        raise Conflict(f"cannot {command} a study that is {study.status}")
    notes: list[str] = []
    if command == "pause":
        study.status = "paused"
    elif command == "resume":
        study.status = "running"
    else:
        study.status = "cancelled"
        study.finished_at = utcnow()
    audit.commit_with(
        db=db,
        action="session_control",
        object_type="study",
        object_id=study.id,
        user=by,
        site_id=study.site_id,
        old={"status": before},
        new={"status": study.status},
        detail=command,
    )
    if command == "resume":
        for row in _sessions_in(db=db, study_id=study.id, statuses=("queued",)):
            enqueue(row.id)
        advance(db=db, study_id=study.id)
    elif command == "cancel":
        for row in _sessions_in(db=db, study_id=study.id, statuses=lifecycle.ACTIVE_STATUSES):
            try:
                sessions.control(db=db, row=row, command="stop", user_id=by.id)
            except Exception as exc:  # ended meanwhile, or its process is not reachable
                notes.append(f"session {row.id}: {exc}")
        if notes:
            log.warning("study %s cancel: %s", study.id, "; ".join(notes))
    db.refresh(study)
    return study


def summary(study: Study) -> dict[str, Any]:
    return {"id": study.id, "status": study.status}
