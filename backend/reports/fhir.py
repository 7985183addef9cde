"""FHIR R4 export of a patient's record as one ``collection`` Bundle.

Contents (see ``docs/CLINICAL.md``, "Codes"): the Patient (pseudonymised: the site's
patient code as identifier, never a name), a local CodeSystem for FMA-UE and ARAT
(no LOINC codes exist for these scores), a Questionnaire per instrument, one
QuestionnaireResponse per assessment with every item score, one Observation per
total and per subtotal (laterality as SNOMED CT body site), and one Procedure per
session. Simulated assessments (``rehab demo``) carry the meta tag ``simulated``.
Ids are stable (``urn:uuid`` v5 of the object), so exporting twice gives the same
Bundle apart from its timestamp.
"""

from __future__ import annotations

import uuid
from datetime import UTC
from typing import Any

from backend.assessments.instruments import CATALOGS
from backend.reports.service import AssessmentRow, History, SessionSummary

BASE = "urn:rehab-station"
CODE_SYSTEM_URL = "https://rehab-station.example.org/fhir/CodeSystem/upper-limb-assessment"
TAG_SYSTEM = "https://rehab-station.example.org/fhir/CodeSystem/record-tag"
SNOMED = "http://snomed.info/sct"
LATERALITY = {"right": ("24028007", "Right (qualifier value)"), "left": ("7771000", "Left")}
INSTRUMENT_NAMES = {"fmaue": "FMA-UE", "arat": "ARAT"}
PROCEDURE_STATUS = {
    "queued": "preparation",
    "running": "in-progress",
    "paused": "on-hold",
    "estopped": "on-hold",
    "completed": "completed",
    "stopped": "stopped",
    "interrupted": "stopped",
    "failed": "stopped",
}
_NS = uuid.uuid5(uuid.NAMESPACE_URL, BASE)


def total_code(instrument: str) -> str:
    return "fmaue-motor-total" if instrument == "fmaue" else "arat-total"


def group_code(instrument: str, group: str) -> str:
    return f"{instrument}-{group.lower()}"


def item_code(instrument: str, key: str) -> str:
    return f"{instrument}-{key.replace('.', '-').replace('_', '-').lower()}"


def questionnaire_url(instrument: str) -> str:
    return f"https://rehab-station.example.org/fhir/Questionnaire/{instrument}"


def _urn(*parts: object) -> str:
    return f"urn:uuid:{uuid.uuid5(_NS, '/'.join(str(p) for p in parts))}"


def _coding(code: str, display: str) -> dict[str, Any]:
    return {"system": CODE_SYSTEM_URL, "code": code, "display": display}


def _laterality(side: str) -> dict[str, Any]:
    code, display = LATERALITY[side]
    return {"coding": [{"system": SNOMED, "code": code, "display": display}], "text": side}


def _simulated_meta(row: AssessmentRow) -> dict[str, Any]:
    if not row.simulated:
        return {}
    return {
        "meta": {
            "tag": [
                {"system": TAG_SYSTEM, "code": "simulated", "display": "simulated (rehab demo)"}
            ]
        }
    }


def code_system() -> dict[str, Any]:
    concepts: list[dict[str, Any]] = []
    for instrument, cat in CATALOGS.items():
        name = INSTRUMENT_NAMES[instrument]
        concepts.append({"code": total_code(instrument), "display": f"{cat.title}, total"})
        for group, label in cat.groups.items():
            concepts.append(
                {"code": group_code(instrument, group), "display": f"{name} subtotal: {label}"}
            )
        for item in cat.items:
            concepts.append(
                {"code": item_code(instrument, item.key), "display": f"{name} {item.label}"}
            )
    return {
        "resourceType": "CodeSystem",
        "id": "upper-limb-assessment",
        "url": CODE_SYSTEM_URL,
        "name": "UpperLimbAssessment",
        "title": "FMA-UE and ARAT totals, subtotals and items (local codes)",
        "status": "active",
        "content": "complete",
        "caseSensitive": True,
        "count": len(concepts),
        "concept": concepts,
    }


def questionnaire(instrument: str) -> dict[str, Any]:
    cat = CATALOGS[instrument]
    groups = []
    for group, label in cat.groups.items():
        groups.append(
            {
                "linkId": group,
                "text": label,
                "type": "group",
                "code": [_coding(group_code(instrument, group), label)],
                "item": [
                    {
                        "linkId": item.key,
                        "text": item.label,
                        "type": "integer",
                        "code": [_coding(item_code(instrument, item.key), item.label)],
                        "answerOption": [{"valueInteger": v} for v in item.allowed],
                    }
                    for item in cat.items
                    if item.group == group
                ],
            }
        )
    return {
        "resourceType": "Questionnaire",
        "id": instrument,
        "url": questionnaire_url(instrument),
        "name": INSTRUMENT_NAMES[instrument].replace("-", ""),
        "title": cat.title,
        "status": "active",
        "subjectType": ["Patient"],
        "code": [_coding(total_code(instrument), f"{cat.title}, total")],
        "item": groups,
    }


def patient_resource(h: History) -> dict[str, Any]:
    p = h.patient
    out: dict[str, Any] = {
        "resourceType": "Patient",
        "id": f"patient-{p.id}",
        "identifier": [
            {
                "use": "usual",
                "system": f"https://rehab-station.example.org/fhir/site/{h.site_code}/patient-code",
                "value": p.code,
            }
        ],
        "active": p.archived_at is None,
    }
    if p.sex in ("female", "male", "other", "unknown"):
        out["gender"] = p.sex
    if p.birth_year is not None and not h.pseudonymised:
        out["birthDate"] = f"{p.birth_year:04d}"
    return out


def _response(a: AssessmentRow, patient_ref: str) -> dict[str, Any]:
    cat = CATALOGS[a.instrument]
    return {
        "resourceType": "QuestionnaireResponse",
        "id": f"assessment-{a.id}-v{a.version}",
        **_simulated_meta(a),
        "questionnaire": questionnaire_url(a.instrument),
        "status": "completed",
        "subject": {"reference": patient_ref},
        "authored": a.assessed_on.isoformat(),
        "item": [
            {
                "linkId": group,
                "text": label,
                "item": [
                    {
                        "linkId": item.key,
                        "text": item.label,
                        "answer": [{"valueInteger": a.items[item.key]}],
                    }
                    for item in cat.items
                    if item.group == group and item.key in a.items
                ],
            }
            for group, label in cat.groups.items()
        ],
    }


def _observation(
    a: AssessmentRow, code: str, display: str, value: int, patient_ref: str, qr_ref: str
) -> dict[str, Any]:
    return {
        "resourceType": "Observation",
        "id": f"assessment-{a.id}-v{a.version}-{code}",
        **_simulated_meta(a),
        "status": "final",
        "category": [
            {
                "coding": [
                    {
                        "system": "http://terminology.hl7.org/CodeSystem/observation-category",
                        "code": "survey",
                        "display": "Survey",
                    }
                ]
            }
        ],
        "code": {"coding": [_coding(code, display)], "text": display},
        "subject": {"reference": patient_ref},
        "effectiveDateTime": a.assessed_on.isoformat(),
        "valueInteger": value,
        "bodySite": _laterality(a.arm),
        "derivedFrom": [{"reference": qr_ref}],
        **({"note": [{"text": "simulated by rehab demo"}]} if a.simulated else {}),
    }


def _procedure(h: History, s: SessionSummary, patient_ref: str) -> dict[str, Any]:
    out: dict[str, Any] = {
        "resourceType": "Procedure",
        "id": f"session-{s.id}",
        "status": PROCEDURE_STATUS.get(s.status, "unknown"),
        "code": {
            "coding": [
                {
                    "system": CODE_SYSTEM_URL.replace("upper-limb-assessment", "station-session"),
                    "code": s.kind,
                    "display": f"Robot/FES-assisted upper-limb training ({s.kind})",
                }
            ],
            "text": f"Upper-limb training session {s.number} ({s.kind})",
        },
        "subject": {"reference": patient_ref},
        "bodySite": [_laterality(h.patient.affected_side)],
        "note": [
            {
                "text": (
                    f"{len(s.trials)} of {s.trials_total} trials; RMS error first/last assisted "
                    f"trial {s.assisted_first!r}/{s.assisted_last!r} {s.error_unit}; "
                    f"peak pulse width {s.peak_pulse_width_us!r} us; "
                    f"safety events {len(s.safety_events)}"
                )
            }
        ],
    }
    start = s.started_at or s.created_at
    period: dict[str, str] = {"start": start.astimezone(UTC).isoformat()}
    if s.finished_at is not None:
        period["end"] = s.finished_at.astimezone(UTC).isoformat()
    out["performedPeriod"] = period
    return out


def bundle(h: History) -> dict[str, Any]:
    """The Bundle (type ``collection``) as JSON-ready dicts."""
    pid = h.patient.id
    patient_ref = _urn("patient", pid)
    entries: list[dict[str, Any]] = [
        {"fullUrl": patient_ref, "resource": patient_resource(h)},
        {"fullUrl": _urn("codesystem", CODE_SYSTEM_URL), "resource": code_system()},
    ]
    for instrument in CATALOGS:
        entries.append(
            {"fullUrl": _urn("questionnaire", instrument), "resource": questionnaire(instrument)}
        )
    for a in h.assessments:
        qr_ref = _urn("assessment", a.id, a.version)
        entries.append({"fullUrl": qr_ref, "resource": _response(a, patient_ref)})
        cat = CATALOGS[a.instrument]
        name = INSTRUMENT_NAMES[a.instrument]
        observations = [(total_code(a.instrument), f"{cat.title}, total", a.total)] + [
            (group_code(a.instrument, g), f"{name} subtotal: {label}", a.subtotals[g])
            for g, label in cat.groups.items()
            if g in a.subtotals
        ]
        for code, display, value in observations:
            entries.append(
                {
                    "fullUrl": _urn("observation", a.id, a.version, code),
                    "resource": _observation(a, code, display, value, patient_ref, qr_ref),
                }
            )
    for s in h.sessions:
        entries.append(
            {"fullUrl": _urn("session", s.id), "resource": _procedure(h, s, patient_ref)}
        )
    return {
        "resourceType": "Bundle",
        "id": str(uuid.uuid5(_NS, f"bundle/{pid}")),
        "type": "collection",
        "timestamp": h.generated_at.astimezone(UTC).isoformat(timespec="seconds"),
        "entry": entries,
    }
