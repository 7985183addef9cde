"""Muscle model routes."""

from __future__ import annotations

from fastapi import APIRouter

from backend.api_docs import ONE_OBJECT
from backend.deps import SessionDep
from backend.identification import service
from backend.identification.schemas import MuscleModelList, MuscleModelRead
from backend.patients.deps import PatientDep

router = APIRouter(tags=["identification"])


@router.get(
    "/patients/{patient_id}/muscle-models", response_model=MuscleModelList, responses=ONE_OBJECT
)
def list_muscle_models(patient: PatientDep, db: SessionDep) -> MuscleModelList:
    """The patient's identified muscle models, newest first."""
    rows = service.list_for_patient(db=db, patient_id=patient.id)
    return MuscleModelList(data=[MuscleModelRead.model_validate(r) for r in rows], count=len(rows))
