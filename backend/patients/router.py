"""Patient routes; every lookup goes through ``backend.patients.deps`` (``authorize``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, status

from backend.api_docs import CHANGE, LOGGED_IN, ONE_OBJECT
from backend.deps import AccessDep, Clinician, SessionDep, authorize
from backend.patients import service
from backend.patients.deps import PatientDep, WritablePatientDep
from backend.patients.schemas import PatientCreate, PatientList, PatientRead, PatientUpdate, Side

router = APIRouter(prefix="/patients", tags=["patients"])


@router.get("", response_model=PatientList, responses=LOGGED_IN)
def list_patients(
    db: SessionDep,
    access: AccessDep,
    q: Annotated[str | None, Query(max_length=40, description="part of the code")] = None,
    site_id: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None,
    affected_side: Side | None = None,
    archived: Annotated[bool | None, Query(description="null: both")] = False,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=2**31 - 1)] = 0,
) -> PatientList:
    """Patients of the sites you may read, searched by code, filtered, paginated."""
    rows, count = service.list_(
        db=db,
        site_ids=access.readable_site_ids,
        q=q,
        site_id=site_id,
        affected_side=affected_side,
        archived=archived,
        limit=limit,
        offset=offset,
    )
    return PatientList(
        data=[service.read(r, pseudonymised=access.pseudonymised) for r in rows], count=count
    )


@router.post("", response_model=PatientRead, status_code=status.HTTP_201_CREATED, responses=CHANGE)
def create_patient(
    body: PatientCreate,
    db: SessionDep,
    access: AccessDep,
    user: Clinician,
    site_id: Annotated[
        int | None, Query(ge=1, le=2**31 - 1, description="admins: the site; default your own")
    ] = None,
) -> PatientRead:
    """Create a patient in your site."""
    target = site_id if site_id is not None else user.site_id
    authorize(
        db=db, access=access, action="write", site_id=target, object_type="site", object_id=target
    )
    patient = service.create(db=db, body=body, site_id=target, by=user)
    return service.read(patient, pseudonymised=False)


@router.get("/{patient_id}", response_model=PatientRead, responses=ONE_OBJECT)
def get_patient(patient: PatientDep, access: AccessDep) -> PatientRead:
    """One patient."""
    return service.read(patient, pseudonymised=access.pseudonymised)


@router.patch("/{patient_id}", response_model=PatientRead, responses=CHANGE)
def update_patient(
    patient: WritablePatientDep, body: PatientUpdate, db: SessionDep, user: Clinician
) -> PatientRead:
    """Change a patient's record (null segment lengths are derived again)."""
    return service.read(
        service.update(db=db, patient=patient, body=body, by=user), pseudonymised=False
    )


@router.post("/{patient_id}/archive", response_model=PatientRead, responses=CHANGE)
def archive_patient(patient: WritablePatientDep, db: SessionDep, user: Clinician) -> PatientRead:
    """Archive a patient (records are never deleted)."""
    return service.read(service.archive(db=db, patient=patient, by=user), pseudonymised=False)
