"""Patient lookups shared by every router that works on a patient's records.

Each goes through ``backend.deps.authorize``: out of reach answers 404 (as if the
patient did not exist), readable but not writable 403.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path

from backend.deps import AccessDep, SessionDep, authorize
from backend.patients import service
from backend.patients.models import Patient

PatientId = Annotated[int, Path(ge=1, le=2**31 - 1)]


def patient_for(*, db: SessionDep, access: AccessDep, patient_id: int, write: bool) -> Patient:
    """Load a patient the user may read (404 otherwise) or change (403 if only readable)."""
    patient = service.get_or_raise(db=db, patient_id=patient_id)
    authorize(
        db=db,
        access=access,
        action="write" if write else "read",
        site_id=patient.site_id,
        object_type="patient",
        object_id=patient_id,
    )
    return patient


def valid_patient(patient_id: PatientId, db: SessionDep, access: AccessDep) -> Patient:
    return patient_for(db=db, access=access, patient_id=patient_id, write=False)


def writable_patient(patient_id: PatientId, db: SessionDep, access: AccessDep) -> Patient:
    return patient_for(db=db, access=access, patient_id=patient_id, write=True)


PatientDep = Annotated[Patient, Depends(valid_patient)]
WritablePatientDep = Annotated[Patient, Depends(writable_patient)]
