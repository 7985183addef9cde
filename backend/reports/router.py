"""Export routes: progress report PDF, CSV, FHIR Bundle, research archive, trial replays.

Every route looks its object up through the same dependencies as the records
(``valid_patient``, ``valid_session``: out of reach answers 404), and every download
is written to the audit trail as ``export``. A researcher's exports are pseudonymised.
"""

from __future__ import annotations

import json
from datetime import date
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import HTMLResponse, Response

from backend.api_docs import CHANGE, ONE_OBJECT
from backend.audit import service as audit
from backend.auth.models import User
from backend.deps import AccessDep, CurrentUser, SessionDep
from backend.errors import Conflict, unprocessable
from backend.http_cache import IMMUTABLE, NOT_MODIFIED, cached, none_match, not_modified
from backend.patients import service as patients
from backend.patients.deps import PatientDep
from backend.reports import csv_export, fhir, pdf, replay, research, service
from backend.sessions import service as sessions
from backend.sessions.deps import SessionRowDep

router = APIRouter(tags=["reports"])

Since = Annotated[date | None, Query(description="first day included (YYYY-MM-DD)")]
Until = Annotated[date | None, Query(description="last day included (YYYY-MM-DD)")]
TrialIndex = Annotated[int, Path(ge=0, le=2**31 - 1, description="0-based trial index")]


def _audit(
    *,
    db: SessionDep,
    user: User,
    object_type: str,
    object_id: object,
    site_id: int | None,
    fmt: str,
    pseudonymised: bool,
    **extra: Any,
) -> None:
    audit.commit_with(
        db=db,
        action="export",
        object_type=object_type,
        object_id=object_id,
        user=user,
        site_id=site_id,
        new={"format": fmt, "pseudonymised": pseudonymised, **extra},
    )


def _attachment(body: bytes | str, media_type: str, filename: str) -> Response:
    return Response(
        content=body,
        media_type=media_type,
        headers={
            "Content-Disposition": f'attachment; filename="{filename}"',
            "Cache-Control": "no-store",
        },
    )


def _check_range(since: date | None, until: date | None) -> None:
    if since is not None and until is not None and since > until:
        raise unprocessable("query", "until", msg="until is before since", type_="date_range")


def _safe_code(code: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in code)


PDF_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"content": {"application/pdf": {}}, "description": "the report"}
}
CSV_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"content": {"text/csv": {}}, "description": "CSV, units in the header"}
}


@router.get(
    "/patients/{patient_id}/report.pdf",
    response_class=Response,
    responses={**PDF_RESPONSE, **ONE_OBJECT},
)
def patient_report(
    patient: PatientDep,
    db: SessionDep,
    access: AccessDep,
    user: CurrentUser,
    since: Since = None,
    until: Until = None,
    planned_sessions: Annotated[
        int | None, Query(ge=1, le=1000, description="for adherence; default: sessions created")
    ] = None,
) -> Response:
    """The patient's progress report (PDF), optionally for a date range."""
    _check_range(since, until)
    h = service.history(
        db=db,
        patient=patient,
        pseudonymised=access.pseudonymised,
        since=since,
        until=until,
        planned_sessions=planned_sessions,
    )
    data = pdf.build_pdf(h)
    _audit(
        db=db,
        user=user,
        object_type="patient",
        object_id=patient.id,
        site_id=patient.site_id,
        fmt="report.pdf",
        pseudonymised=h.pseudonymised,
        since=since,
        until=until,
    )
    return _attachment(data, "application/pdf", f"report-{_safe_code(patient.code)}.pdf")


@router.get(
    "/patients/{patient_id}/trials.csv",
    response_class=Response,
    responses={**CSV_RESPONSE, **ONE_OBJECT},
)
def patient_trials_csv(
    patient: PatientDep,
    db: SessionDep,
    access: AccessDep,
    user: CurrentUser,
    since: Since = None,
    until: Until = None,
) -> Response:
    """Every trial of the patient, one row each, every metric (units in the header)."""
    _check_range(since, until)
    h = service.history(
        db=db, patient=patient, pseudonymised=access.pseudonymised, since=since, until=until
    )
    text = csv_export.trials_csv(patient_code=patient.code, sessions=h.sessions)
    _audit(
        db=db,
        user=user,
        object_type="patient",
        object_id=patient.id,
        site_id=patient.site_id,
        fmt="trials.csv",
        pseudonymised=access.pseudonymised,
    )
    return _attachment(text, "text/csv", f"trials-{_safe_code(patient.code)}.csv")


@router.get(
    "/sessions/{session_id}/trials.csv",
    response_class=Response,
    responses={**CSV_RESPONSE, **ONE_OBJECT},
)
def session_trials_csv(
    row: SessionRowDep, db: SessionDep, access: AccessDep, user: CurrentUser
) -> Response:
    """The session's trials, one row each, every metric (units in the header)."""
    patient = patients.get_or_raise(db=db, patient_id=row.patient_id)
    h = service.history(
        db=db, patient=patient, pseudonymised=access.pseudonymised, session_id=row.id
    )
    text = csv_export.trials_csv(patient_code=patient.code, sessions=h.sessions)
    _audit(
        db=db,
        user=user,
        object_type="session",
        object_id=row.id,
        site_id=patient.site_id,
        fmt="trials.csv",
        pseudonymised=access.pseudonymised,
    )
    return _attachment(text, "text/csv", f"session-{row.id}-trials.csv")


@router.get(
    "/sessions/{session_id}/trials/{index}/samples.csv",
    response_class=Response,
    responses={**CSV_RESPONSE, **ONE_OBJECT},
)
def trial_samples_csv(
    row: SessionRowDep, index: TrialIndex, db: SessionDep, access: AccessDep, user: CurrentUser
) -> Response:
    """Every stored sample of one trial, the station's documented columns."""
    trial = sessions.get_trial_or_raise(db=db, session_id=row.id, index=index)
    text = csv_export.samples_csv(schema=trial.sample_schema, blob=trial.samples)
    patient = patients.get_or_raise(db=db, patient_id=row.patient_id)
    _audit(
        db=db,
        user=user,
        object_type="trial",
        object_id=trial.id,
        site_id=patient.site_id,
        fmt="samples.csv",
        pseudonymised=access.pseudonymised,
        session_id=row.id,
        index=index,
    )
    return _attachment(text, "text/csv", f"session-{row.id}-trial-{index}-samples.csv")


@router.get(
    "/patients/{patient_id}/fhir",
    response_class=Response,
    responses={
        **{
            200: {
                "content": {"application/fhir+json": {}},
                "description": "FHIR R4 transaction Bundle",
            }
        },
        **ONE_OBJECT,
    },
)
def patient_fhir(
    patient: PatientDep, db: SessionDep, access: AccessDep, user: CurrentUser
) -> Response:
    """The patient's record as a FHIR R4 transaction Bundle (conditional creates)."""
    h = service.history(db=db, patient=patient, pseudonymised=access.pseudonymised)
    shift = research.date_shift_days(db, patient) if access.pseudonymised else 0
    body = json.dumps(fhir.bundle(h, shift_days=shift), separators=(",", ":"))
    _audit(
        db=db,
        user=user,
        object_type="patient",
        object_id=patient.id,
        site_id=patient.site_id,
        fmt="fhir",
        pseudonymised=access.pseudonymised,
    )
    return Response(
        content=body,
        media_type="application/fhir+json",
        headers={"Content-Disposition": f'inline; filename="fhir-{_safe_code(patient.code)}.json"'},
    )


def _file_responses(media_type: str, description: str) -> dict[int | str, dict[str, Any]]:
    """A file download's 200 and the errors of a one-object route."""
    return {200: {"content": {media_type: {}}, "description": description}, **ONE_OBJECT}


@router.get(
    "/patients/{patient_id}/research.zip",
    response_class=Response,
    responses=_file_responses(
        "application/zip", "tidy CSVs and their data dictionary (REDCap layout)"
    ),
)
def patient_research_zip(
    patient: PatientDep, db: SessionDep, access: AccessDep, user: CurrentUser
) -> Response:
    """The research archive of the patient (dates shifted per patient for a researcher)."""
    return _research_export(
        patient, db, access, user, research.archive, "research.zip", "application/zip"
    )


@router.get(
    "/patients/{patient_id}/timeseries.mat",
    response_class=Response,
    responses=_file_responses(
        "application/x-matlab-data", "every trial's samples, MATLAB v5 (a cell array of structs)"
    ),
)
def patient_timeseries_mat(
    patient: PatientDep, db: SessionDep, access: AccessDep, user: CurrentUser
) -> Response:
    """Every stored trial time series of the patient as a MATLAB .mat file."""
    return _research_export(
        patient,
        db,
        access,
        user,
        research.timeseries_mat,
        "timeseries.mat",
        "application/x-matlab-data",
    )


def _research_export(
    patient: Any,
    db: SessionDep,
    access: Any,
    user: Any,
    build: Any,
    fmt: str,
    media_type: str,
) -> Response:
    """One patient's research file (``fmt`` names it and its audit row), built by
    ``build(db, selection)``; dates shifted per patient for a researcher."""
    sel = research.select_patients(db, [patient], pseudonymised=access.pseudonymised)
    data = build(db, sel)
    _audit(
        db=db,
        user=user,
        object_type="patient",
        object_id=patient.id,
        site_id=patient.site_id,
        fmt=fmt,
        pseudonymised=access.pseudonymised,
    )
    stem, _, ext = fmt.partition(".")
    return _attachment(data, media_type, f"{stem}-{_safe_code(patient.code)}.{ext}")


def _recording(db: SessionDep, row: Any, index: int) -> tuple[bytes, Any]:
    trial = sessions.get_trial_or_raise(db=db, session_id=row.id, index=index)
    patient = patients.get_or_raise(db=db, patient_id=row.patient_id)
    try:
        return replay.recording(session=row, patient=patient, trial=trial), patient
    except replay.ReplayUnavailable as exc:
        raise Conflict(f"no replay: {exc}") from None


@router.get(
    "/sessions/{session_id}/trials/{index}/replay/",
    response_class=HTMLResponse,
    responses=ONE_OBJECT,
)
def replay_page(row: SessionRowDep, index: TrialIndex, db: SessionDep) -> HTMLResponse:
    """viser's client page; it plays ``recording.viser`` given as ``?playbackPath=``."""
    sessions.get_trial_or_raise(db=db, session_id=row.id, index=index)
    return HTMLResponse(replay.client_page(), headers={"Cache-Control": "no-store"})


@router.get(
    "/sessions/{session_id}/trials/{index}/replay/recording.viser",
    response_class=Response,
    responses={**{200: {"content": {"application/octet-stream": {}}}}, **CHANGE, **NOT_MODIFIED},
)
def replay_recording(
    row: SessionRowDep, index: TrialIndex, db: SessionDep, request: Request
) -> Response:
    """The trial's viser recording, built from its stored samples (cached).

    A stored trial never changes: a strong `ETag` (from the trial and its samples) and
    `Cache-Control: private, max-age=86400`; `If-None-Match` with that tag answers 304
    without building or reading the recording.
    """
    trial = sessions.get_trial_or_raise(db=db, session_id=row.id, index=index)
    etag = replay.recording_etag(trial)
    if none_match(request, etag):
        return not_modified(etag, IMMUTABLE)
    data, _ = _recording(db, row, index)
    return cached(request, etag, data, "application/octet-stream")


@router.get(
    "/sessions/{session_id}/trials/{index}/replay.html",
    response_class=Response,
    responses={**{200: {"content": {"text/html": {}}, "description": "plays offline"}}, **CHANGE},
)
def replay_download(
    row: SessionRowDep, index: TrialIndex, db: SessionDep, access: AccessDep, user: CurrentUser
) -> Response:
    """A standalone HTML file that plays the trial offline."""
    data, patient = _recording(db, row, index)
    html = replay.standalone_html(
        data, title=f"Replay: patient {patient.code}, session {row.id}, trial {index + 1}"
    )
    _audit(
        db=db,
        user=user,
        object_type="session",
        object_id=row.id,
        site_id=patient.site_id,
        fmt="replay.html",
        pseudonymised=access.pseudonymised,
        index=index,
    )
    return _attachment(html, "text/html", f"replay-session-{row.id}-trial-{index}.html")
