"""Study routes: create, list, read (progress), control, results and the CSV export.

Access (``backend.deps.may_run_studies``): researchers create, run and control studies
at their own site, admins anywhere; therapists do not run studies. A study out of the
user's reach answers 404 as if it did not exist. Every action is audited.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Response, status

from backend.api_docs import CHANGE, LOGGED_IN, ONE_OBJECT
from backend.audit import service as audit
from backend.deps import AccessDep, SessionDep, deny, may_run_studies
from backend.errors import NotFound, NotPermitted
from backend.studies import results as study_results
from backend.studies import service
from backend.studies.models import Study
from backend.studies.schemas import StudyControl, StudyCreate, StudyList, StudyRead, StudyResults

router = APIRouter(prefix="/studies", tags=["studies"])

StudyId = Annotated[int, Path(ge=1, le=2**31 - 1)]
CSV: dict[int | str, dict[str, Any]] = {200: {"content": {"text/csv": {}}, "description": "CSV"}}


def _study(db: SessionDep, access: AccessDep, study_id: int) -> Study:
    study = db.get(Study, study_id)
    if study is None or not may_run_studies(access, study.site_id):
        raise deny(
            db=db,
            access=access,
            refusal=NotFound,
            object_type="study",
            object_id=study_id,
            why=f"study {study_id} does not exist or is outside the studies of {access.user.email}",
        )
    return study


@router.post("", response_model=StudyRead, status_code=status.HTTP_201_CREATED, responses=CHANGE)
def create_study(body: StudyCreate, db: SessionDep, access: AccessDep) -> StudyRead:
    """Create a study: its virtual patients, their randomisation, and the first session of
    each patient queued (below live sessions)."""
    site_id = body.site_id if body.site_id is not None else access.user.site_id
    if not may_run_studies(access, site_id):
        raise deny(
            db=db,
            access=access,
            refusal=NotPermitted,
            object_type="study",
            object_id=None,
            why=f"a {access.user.role} cannot run studies at site {site_id}",
        )
    study = service.create(db=db, body=body, site_id=int(site_id), by=access.user)
    return service.read(db=db, study=study)


@router.get("", response_model=StudyList, responses=LOGGED_IN)
def list_studies(db: SessionDep, access: AccessDep) -> StudyList:
    """The studies you may run (researchers: your site's)."""
    if access.user.role not in ("admin", "researcher"):
        return StudyList(items=[], total=0)
    site_ids = None if access.user.role == "admin" else frozenset({access.user.site_id})
    items = [service.read(db=db, study=s) for s in service.list_(db=db, site_ids=site_ids)]
    return StudyList(items=items, total=len(items))


@router.get("/{study_id}", response_model=StudyRead, responses=ONE_OBJECT)
def get_study(
    study_id: StudyId, db: SessionDep, access: AccessDep, response: Response
) -> StudyRead:
    """A study with its progress: sessions done / total, rate and ETA, and its patients."""
    response.headers["Cache-Control"] = "no-store"
    return service.read(db=db, study=_study(db, access, study_id))


@router.post("/{study_id}/control", response_model=StudyRead, responses=CHANGE)
def control_study(
    study_id: StudyId, body: StudyControl, db: SessionDep, access: AccessDep
) -> StudyRead:
    """pause (no new session starts), resume, or cancel (its active sessions stop)."""
    study = _study(db, access, study_id)
    study = service.control(db=db, study=study, command=body.command, by=access.user)
    return service.read(db=db, study=study)


def _audit_export(db: SessionDep, access: AccessDep, study: Study, what: str) -> None:
    audit.commit_with(
        db=db,
        action="export",
        object_type="study",
        object_id=study.id,
        user=access.user,
        site_id=study.site_id,
        detail=what,
    )


@router.get("/{study_id}/results", response_model=StudyResults, responses=ONE_OBJECT)
def get_results(study_id: StudyId, db: SessionDep, access: AccessDep) -> StudyResults:
    """Per arm and outcome: mean, sd, 95 % CI at baseline and each session; between arms:
    the difference at the last session and in the change from baseline (Welch)."""
    study = _study(db, access, study_id)
    out = study_results.results(db=db, study=study)
    _audit_export(db, access, study, "results")
    return out


@router.get("/{study_id}/results.csv", response_class=Response, responses={**ONE_OBJECT, **CSV})
def export_csv(study_id: StudyId, db: SessionDep, access: AccessDep) -> Response:
    """One row per patient x session x outcome (session 0 = baseline)."""
    study = _study(db, access, study_id)
    text = study_results.to_csv(study_results.table(db=db, study=study))
    _audit_export(db, access, study, "results.csv")
    return _attachment(text, f"study-{study.id}-results.csv")


@router.get(
    "/{study_id}/data-dictionary.csv", response_class=Response, responses={**ONE_OBJECT, **CSV}
)
def export_dictionary(study_id: StudyId, db: SessionDep, access: AccessDep) -> Response:
    """The meaning and unit of every column and outcome of the results CSV."""
    study = _study(db, access, study_id)
    text = study_results.data_dictionary(study, study_results.table(db=db, study=study))
    _audit_export(db, access, study, "data-dictionary.csv")
    return _attachment(text, f"study-{study.id}-data-dictionary.csv")


PDF: dict[int | str, dict[str, Any]] = {
    200: {"content": {"application/pdf": {}}, "description": "PDF"}
}


@router.get("/{study_id}/report.pdf", response_class=Response, responses={**ONE_OBJECT, **PDF})
def study_report(study_id: StudyId, db: SessionDep, access: AccessDep) -> Response:
    """The study report: outcome over sessions per arm with 95 % CI bands, the summary
    tables, and a forest plot of the differences between arms."""
    from backend.studies.pdf import build_study_pdf

    study = _study(db, access, study_id)
    data = build_study_pdf(study, study_results.results(db=db, study=study))
    _audit_export(db, access, study, "report.pdf")
    return Response(
        content=data,
        media_type="application/pdf",
        headers={"Content-Disposition": f'attachment; filename="study-{study.id}.pdf"'},
    )


def _attachment(text: str, name: str) -> Response:
    return Response(
        content=text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )
