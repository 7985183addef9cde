"""Assessment logic: score on the server, store item level, correct by adding versions."""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.assessments.instruments import CATALOGS, ItemError, Scored, score
from backend.assessments.models import Assessment, AssessmentVersion
from backend.assessments.schemas import (
    AssessmentCorrection,
    AssessmentCreate,
    AssessmentRead,
    Change,
    InstrumentCatalog,
    InstrumentInfo,
    ItemInfo,
    VersionRead,
)
from backend.audit import service as audit
from backend.auth.models import User
from backend.errors import Conflict, Invalid, InvalidField, NotFound
from backend.patients.models import Patient


def catalog() -> InstrumentCatalog:
    return InstrumentCatalog(
        data=[
            InstrumentInfo(
                instrument=c.instrument,
                title=c.title,
                max_total=c.max_total,
                mcid=c.mcid,
                groups=c.groups,
                group_max={
                    g: sum(max(i.allowed) for i in c.items if i.group == g) for g in c.groups
                },
                items=[
                    ItemInfo(key=i.key, label=i.label, allowed=list(i.allowed), group=i.group)
                    for i in c.items
                ],
            )
            for c in CATALOGS.values()
        ]
    )


def _scored_or_422(instrument: str, items: dict[str, int | None]) -> Scored:
    result = score(instrument, items)
    if isinstance(result, list):
        raise Invalid([_error(e) for e in result])
    return result


def _error(e: ItemError) -> InvalidField:
    return {"loc": ["body", "items", e.item], "msg": e.msg, "type": "item_value"}


def get_or_raise(*, db: Session, assessment_id: int) -> Assessment:
    row = db.get(Assessment, assessment_id)
    if row is None:
        raise NotFound(f"assessment {assessment_id} not found")
    return row


def site_of(*, db: Session, assessment: Assessment) -> int | None:
    return db.scalar(select(Patient.site_id).where(Patient.id == assessment.patient_id))


def current(*, db: Session, assessment: Assessment) -> AssessmentVersion:
    row = db.scalar(
        select(AssessmentVersion).where(
            AssessmentVersion.assessment_id == assessment.id,
            AssessmentVersion.version == assessment.current_version,
        )
    )
    assert row is not None
    return row


def read(
    *, assessment: Assessment, version: AssessmentVersion, pseudonymised: bool
) -> AssessmentRead:
    return AssessmentRead(
        id=assessment.id,
        patient_id=assessment.patient_id,
        instrument=assessment.instrument,  # type: ignore[arg-type]
        version=version.version,
        assessed_on=version.assessed_on,
        assessor=version.assessor,
        phase=version.phase,  # type: ignore[arg-type]
        arm=version.arm,  # type: ignore[arg-type]
        items=version.items,
        implied_items=version.implied_items,
        subtotals=version.subtotals,
        total=version.total,
        max_total=CATALOGS[assessment.instrument].max_total,
        notes=None if pseudonymised else version.notes,
        created_at=assessment.created_at,
        changed_at=version.changed_at,
        changed_by_email=version.changed_by_email,
    )


def create(*, db: Session, patient: Patient, body: AssessmentCreate, by: User) -> Assessment:
    if patient.archived_at is not None:
        raise Conflict(f"patient {patient.id} is archived")
    scored = _scored_or_422(body.instrument, body.items)
    row = Assessment(patient_id=patient.id, instrument=body.instrument, created_by_id=by.id)
    db.add(row)
    db.flush()
    version = _version(row.id, 1, body, scored, by, reason="")
    db.add(version)
    db.flush()
    audit.commit_with(
        db=db,
        action="create",
        object_type="assessment",
        object_id=row.id,
        user=by,
        site_id=patient.site_id,
        new={"instrument": body.instrument, "patient_id": patient.id, **version.values()},
    )
    return row


def _version(
    assessment_id: int,
    number: int,
    body: AssessmentCreate | AssessmentCorrection,
    scored: Scored,
    by: User,
    *,
    reason: str,
) -> AssessmentVersion:
    """Version ``number`` of an assessment from the entered form and its server scoring."""
    return AssessmentVersion(
        assessment_id=assessment_id,
        version=number,
        assessed_on=body.assessed_on,
        assessor=body.assessor,
        phase=body.phase,
        arm=body.arm,
        items=scored.items,
        implied_items=scored.implied,
        subtotals=scored.subtotals,
        total=scored.total,
        notes=body.notes,
        reason=reason,
        changed_by_id=by.id,
        changed_by_email=by.email,
    )


def correct(
    *, db: Session, assessment: Assessment, body: AssessmentCorrection, by: User
) -> AssessmentVersion:
    scored = _scored_or_422(assessment.instrument, body.items)
    before = current(db=db, assessment=assessment)
    version = _version(
        assessment.id, assessment.current_version + 1, body, scored, by, reason=body.reason
    )
    db.add(version)
    assessment.current_version = version.version
    db.flush()
    old, new = audit.diff(before.values(), version.values())
    audit.commit_with(
        db=db,
        action="update",
        object_type="assessment",
        object_id=assessment.id,
        user=by,
        site_id=site_of(db=db, assessment=assessment),
        old=old,
        new=new,
        detail=f"version {version.version}: {body.reason}",
    )
    return version


def list_for_patient(
    *, db: Session, patient_id: int, instrument: str | None, phase: str | None
) -> list[tuple[Assessment, AssessmentVersion]]:
    stmt = (
        select(Assessment, AssessmentVersion)
        .join(
            AssessmentVersion,
            (AssessmentVersion.assessment_id == Assessment.id)
            & (AssessmentVersion.version == Assessment.current_version),
        )
        .where(Assessment.patient_id == patient_id)
    )
    if instrument is not None:
        stmt = stmt.where(Assessment.instrument == instrument)
    if phase is not None:
        stmt = stmt.where(AssessmentVersion.phase == phase)
    stmt = stmt.order_by(AssessmentVersion.assessed_on, Assessment.id)
    return [(a, v) for a, v in db.execute(stmt).all()]


def _changes(prev: dict[str, Any] | None, cur: dict[str, Any]) -> list[Change]:
    if prev is None:
        return []
    out: list[Change] = []
    for key, value in cur.items():
        if key == "items":
            for item, score_ in value.items():
                if prev["items"].get(item) != score_:
                    out.append(
                        Change(field=f"items.{item}", old=prev["items"].get(item), new=score_)
                    )
        elif key != "subtotals" and prev.get(key) != value:
            out.append(Change(field=key, old=prev.get(key), new=value))
    return out


def versions(*, db: Session, assessment: Assessment, pseudonymised: bool) -> list[VersionRead]:
    rows = list(
        db.scalars(
            select(AssessmentVersion)
            .where(AssessmentVersion.assessment_id == assessment.id)
            .order_by(AssessmentVersion.version)
        )
    )
    out: list[VersionRead] = []
    prev: dict[str, Any] | None = None
    for v in rows:
        values = v.values()
        out.append(
            VersionRead(
                version=v.version,
                assessed_on=v.assessed_on,
                assessor=v.assessor,
                phase=v.phase,  # type: ignore[arg-type]
                arm=v.arm,  # type: ignore[arg-type]
                items=v.items,
                subtotals=v.subtotals,
                total=v.total,
                notes=None if pseudonymised else v.notes,
                reason=v.reason,
                changed_at=v.changed_at,
                changed_by_email=v.changed_by_email,
                changes=_changes(prev, values),
            )
        )
        prev = values
    return out


def count_for_patient(*, db: Session, patient_id: int) -> int:
    return (
        db.scalar(
            select(func.count()).select_from(Assessment).where(Assessment.patient_id == patient_id)
        )
        or 0
    )
