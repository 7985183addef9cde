"""Patient logic as plain functions taking the DB session explicitly."""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.audit import service as audit
from backend.auth.models import User
from backend.db import utcnow
from backend.errors import Conflict, NotFound, unprocessable
from backend.patients.models import Patient
from backend.patients.schemas import (
    PatientCreate,
    PatientRead,
    PatientUpdate,
    check_population,
)
from backend.sites.models import Site
from backend.studies import models as _studies  # noqa: F401  (patient.study_id's table)

#: segment length / standing height (Winter; de Leva; docs/MODELS.md#anthropometrics)
SEGMENT_RATIOS = {"upper_arm": 0.186, "forearm": 0.146, "hand": 0.108}
#: used when neither the segment nor the height is known (adult population mean)
POPULATION_MEAN_HEIGHT_M = 1.70
_NOT_NULL = {"affected_side", "max_pulse_width_us", "notes"}


def segment_lengths(
    *, height_m: float | None, measured: dict[str, float | None]
) -> dict[str, tuple[float, bool]]:
    """(length, estimated) per segment: measured if given, else ratio x height."""
    height = height_m if height_m is not None else POPULATION_MEAN_HEIGHT_M
    out: dict[str, tuple[float, bool]] = {}
    for segment, ratio in SEGMENT_RATIOS.items():
        value = measured.get(segment)
        out[segment] = (
            (float(value), False) if value is not None else (round(ratio * height, 4), True)
        )
    return out


def _apply_segments(patient: Patient, measured: dict[str, float | None]) -> None:
    for segment, (length, estimated) in segment_lengths(
        height_m=patient.height_m, measured=measured
    ).items():
        setattr(patient, f"{segment}_length_m", length)
        setattr(patient, f"{segment}_estimated", estimated)


def values(patient: Patient) -> dict[str, Any]:
    return PatientRead.model_validate(patient).model_dump(mode="json")


def read(patient: Patient, *, pseudonymised: bool) -> PatientRead:
    out = PatientRead.model_validate(patient)
    if pseudonymised:
        out.notes = None
    return out


def get(*, db: Session, patient_id: int) -> Patient | None:
    return db.get(Patient, patient_id)


def get_or_raise(*, db: Session, patient_id: int) -> Patient:
    patient = get(db=db, patient_id=patient_id)
    if patient is None:
        raise NotFound(f"patient {patient_id} not found")
    return patient


def list_(
    *,
    db: Session,
    site_ids: frozenset[int] | None,
    q: str | None,
    limit: int,
    offset: int,
    site_id: int | None = None,
    affected_side: str | None = None,
    archived: bool | None = False,
    study_id: int | None = None,
) -> tuple[list[Patient], int]:
    # a study's virtual patients stay out of the clinical list unless their study is asked for
    stmt = select(Patient).where(
        Patient.study_id.is_(None) if study_id is None else Patient.study_id == study_id
    )
    if site_ids is not None:
        stmt = stmt.where(Patient.site_id.in_(site_ids))
    if site_id is not None:
        stmt = stmt.where(Patient.site_id == site_id)
    if affected_side is not None:
        stmt = stmt.where(Patient.affected_side == affected_side)
    if archived is not None:
        stmt = stmt.where(
            Patient.archived_at.is_not(None) if archived else Patient.archived_at.is_(None)
        )
    if q:
        escaped = q.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
        stmt = stmt.where(Patient.code.ilike(f"%{escaped}%", escape="\\"))
    count = db.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = db.scalars(stmt.order_by(Patient.code, Patient.id).limit(limit).offset(offset)).all()
    return list(rows), count


def create(*, db: Session, body: PatientCreate, site_id: int, by: User) -> Patient:
    if db.get(Site, site_id) is None:
        raise NotFound(f"site {site_id} not found")
    exists = select(Patient).where(Patient.site_id == site_id, Patient.code == body.code)
    if db.scalar(exists) is not None:
        raise Conflict(f"a patient with code {body.code} exists")
    fields = body.model_dump(exclude={"upper_arm_length_m", "forearm_length_m", "hand_length_m"})
    patient = Patient(**fields, site_id=site_id, created_by_id=by.id)
    _apply_segments(
        patient,
        {
            "upper_arm": body.upper_arm_length_m,
            "forearm": body.forearm_length_m,
            "hand": body.hand_length_m,
        },
    )
    db.add(patient)
    db.flush()
    audit.commit_with(
        db=db,
        action="create",
        object_type="patient",
        object_id=patient.id,
        user=by,
        site_id=site_id,
        new=values(patient),
    )
    return patient


def update(*, db: Session, patient: Patient, body: PatientUpdate, by: User) -> Patient:
    if patient.archived_at is not None:
        raise Conflict(f"patient {patient.id} is archived")
    before = values(patient)
    changes = body.model_dump(exclude_unset=True)
    measured: dict[str, float | None] = {
        s: (None if getattr(patient, f"{s}_estimated") else getattr(patient, f"{s}_length_m"))
        for s in SEGMENT_RATIOS
    }
    for name, value in changes.items():
        if value is None and name in _NOT_NULL:
            raise unprocessable("body", name, msg=f"{name} cannot be null")
        segment = name.removesuffix("_length_m")
        if segment in SEGMENT_RATIOS:
            measured[segment] = value  # null: derive it again
        else:
            setattr(patient, name, value)
    _apply_segments(patient, measured)
    try:
        check_population(
            patient.population_preset, patient.population_seed, patient.population_overrides
        )
    except ValueError as exc:
        raise unprocessable("body", "population_preset", msg=str(exc)) from exc
    old, new = audit.diff(before, values(patient))
    audit.commit_with(
        db=db,
        action="update",
        object_type="patient",
        object_id=patient.id,
        user=by,
        site_id=patient.site_id,
        old=old,
        new=new,
    )
    return patient


def virtual_patient(patient: Patient) -> dict[str, Any] | None:
    """A simulated patient's virtual-patient record for a station's context, else None."""
    if patient.population_preset is None or patient.population_seed is None:
        return None
    return {
        "preset": patient.population_preset,
        "seed": patient.population_seed,
        "overrides": dict(patient.population_overrides or {}),
    }


def archive(*, db: Session, patient: Patient, by: User) -> Patient:
    if patient.archived_at is not None:
        raise Conflict(f"patient {patient.id} is already archived")
    patient.archived_at = utcnow()
    audit.commit_with(
        db=db,
        action="archive",
        object_type="patient",
        object_id=patient.id,
        user=by,
        site_id=patient.site_id,
        new={"archived_at": patient.archived_at.isoformat()},
    )
    return patient
