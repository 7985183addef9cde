"""Assessment routes: entry, list per patient, one assessment, correction, history."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, status

from backend.api_docs import CHANGE, LOGGED_IN, ONE_OBJECT
from backend.assessments import service
from backend.assessments.models import Assessment
from backend.assessments.schemas import (
    AssessmentCorrection,
    AssessmentCreate,
    AssessmentList,
    AssessmentRead,
    InstrumentCatalog,
    InstrumentName,
    Phase,
    VersionList,
)
from backend.deps import AccessDep, Clinician, CurrentUser, SessionDep, authorize
from backend.patients.deps import PatientDep, WritablePatientDep

router = APIRouter(tags=["assessments"])


def _assessment(db: SessionDep, access: AccessDep, assessment_id: int, write: bool) -> Assessment:
    row = service.get_or_raise(db=db, assessment_id=assessment_id)
    authorize(
        db=db,
        access=access,
        action="write" if write else "read",
        site_id=service.site_of(db=db, assessment=row),
        object_type="assessment",
        object_id=assessment_id,
    )
    return row


def valid_assessment(
    assessment_id: Annotated[int, Path(ge=1, le=2**31 - 1)], db: SessionDep, access: AccessDep
) -> Assessment:
    return _assessment(db, access, assessment_id, write=False)


def writable_assessment(
    assessment_id: Annotated[int, Path(ge=1, le=2**31 - 1)], db: SessionDep, access: AccessDep
) -> Assessment:
    return _assessment(db, access, assessment_id, write=True)


AssessmentDep = Annotated[Assessment, Depends(valid_assessment)]
WritableAssessmentDep = Annotated[Assessment, Depends(writable_assessment)]


@router.get("/instruments", response_model=InstrumentCatalog, responses=LOGGED_IN)
def list_instruments(_user: CurrentUser) -> InstrumentCatalog:
    """FMA-UE and ARAT: items, allowed values, subtotals, maxima and MCIDs."""
    return service.catalog()


@router.get(
    "/patients/{patient_id}/assessments", response_model=AssessmentList, responses=ONE_OBJECT
)
def list_assessments(
    patient: PatientDep,
    db: SessionDep,
    access: AccessDep,
    instrument: InstrumentName | None = None,
    phase: Phase | None = None,
) -> AssessmentList:
    """A patient's assessments (current versions), oldest first."""
    rows = service.list_for_patient(
        db=db, patient_id=patient.id, instrument=instrument, phase=phase
    )
    return AssessmentList(
        data=[
            service.read(assessment=a, version=v, pseudonymised=access.pseudonymised)
            for a, v in rows
        ],
        count=len(rows),
    )


@router.post(
    "/patients/{patient_id}/assessments",
    response_model=AssessmentRead,
    status_code=status.HTTP_201_CREATED,
    responses=CHANGE,
)
def create_assessment(
    patient: WritablePatientDep, body: AssessmentCreate, db: SessionDep, user: Clinician
) -> AssessmentRead:
    """Record an FMA-UE or ARAT; totals are computed here. A bad item is a 422 naming it."""
    row = service.create(db=db, patient=patient, body=body, by=user)
    return service.read(
        assessment=row, version=service.current(db=db, assessment=row), pseudonymised=False
    )


@router.get("/assessments/{assessment_id}", response_model=AssessmentRead, responses=ONE_OBJECT)
def get_assessment(row: AssessmentDep, db: SessionDep, access: AccessDep) -> AssessmentRead:
    """The current version of one assessment."""
    return service.read(
        assessment=row,
        version=service.current(db=db, assessment=row),
        pseudonymised=access.pseudonymised,
    )


@router.put("/assessments/{assessment_id}", response_model=AssessmentRead, responses=CHANGE)
def correct_assessment(
    row: WritableAssessmentDep, body: AssessmentCorrection, db: SessionDep, user: Clinician
) -> AssessmentRead:
    """Correct an assessment: a new version; the old one stays readable."""
    version = service.correct(db=db, assessment=row, body=body, by=user)
    return service.read(assessment=row, version=version, pseudonymised=False)


@router.get(
    "/assessments/{assessment_id}/versions", response_model=VersionList, responses=ONE_OBJECT
)
def list_versions(row: AssessmentDep, db: SessionDep, access: AccessDep) -> VersionList:
    """Every version, oldest first, each with who changed what and why."""
    data = service.versions(db=db, assessment=row, pseudonymised=access.pseudonymised)
    return VersionList(data=data, count=len(data))
