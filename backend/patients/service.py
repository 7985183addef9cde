"""Patient logic as plain functions taking the DB session explicitly."""

from __future__ import annotations

from fastapi import HTTPException, status
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.patients.models import Patient
from backend.patients.schemas import PatientCreate, PatientUpdate


def get(*, db: Session, patient_id: int) -> Patient | None:
    return db.get(Patient, patient_id)


def get_or_raise(*, db: Session, patient_id: int) -> Patient:
    patient = get(db=db, patient_id=patient_id)
    if patient is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"patient {patient_id} not found")
    return patient


def list_(*, db: Session, q: str | None, limit: int, offset: int) -> tuple[list[Patient], int]:
    stmt = select(Patient)
    if q:
        escaped = q.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
        stmt = stmt.where(Patient.code.ilike(f"%{escaped}%", escape="\\"))
    count = db.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = db.scalars(stmt.order_by(Patient.code).limit(limit).offset(offset)).all()
    return list(rows), count


def create(*, db: Session, body: PatientCreate, created_by_id: int) -> Patient:
    if db.scalar(select(Patient).where(Patient.code == body.code)) is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"a patient with code {body.code} exists")
    patient = Patient(**body.model_dump(), created_by_id=created_by_id)
    db.add(patient)
    db.commit()
    return patient


def update(*, db: Session, patient: Patient, body: PatientUpdate) -> Patient:
    for name, value in body.model_dump(exclude_unset=True).items():
        if value is None and name in {"affected_side", "upper_arm_length_m", "forearm_length_m"}:
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"{name} cannot be null")
        setattr(patient, name, value)
    db.commit()
    return patient
