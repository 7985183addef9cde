"""Patient routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query, status

from backend.deps import Clinician, CurrentUser, SessionDep
from backend.patients import service
from backend.patients.models import Patient
from backend.patients.schemas import PatientCreate, PatientList, PatientRead, PatientUpdate

router = APIRouter(prefix="/patients", tags=["patients"])


def valid_patient(patient_id: int, db: SessionDep, _user: CurrentUser) -> Patient:
    return service.get_or_raise(db=db, patient_id=patient_id)


PatientDep = Annotated[Patient, Depends(valid_patient)]


@router.get("", response_model=PatientList)
def list_patients(
    db: SessionDep,
    _user: CurrentUser,
    q: Annotated[str | None, Query(max_length=40)] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> PatientList:
    """Patients, searched by code, paginated."""
    rows, count = service.list_(db=db, q=q, limit=limit, offset=offset)
    return PatientList(data=[PatientRead.model_validate(r) for r in rows], count=count)


@router.post("", response_model=PatientRead, status_code=status.HTTP_201_CREATED)
def create_patient(body: PatientCreate, db: SessionDep, user: Clinician) -> Patient:
    """Create a patient."""
    return service.create(db=db, body=body, created_by_id=user.id)


@router.get("/{patient_id}", response_model=PatientRead)
def get_patient(patient: PatientDep) -> Patient:
    """One patient."""
    return patient


@router.patch("/{patient_id}", response_model=PatientRead)
def update_patient(
    patient: PatientDep, body: PatientUpdate, db: SessionDep, _user: Clinician
) -> Patient:
    """Change a patient's record."""
    return service.update(db=db, patient=patient, body=body)
