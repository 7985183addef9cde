"""Hostile input: NaN, infinity, huge numbers and wrong types in every numeric field are a
422 and store nothing; script and SQL text is stored verbatim."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.backend.clinic import Clinic, fma_items, make_clinic

BAD_NUMBERS = ["NaN", "Infinity", "-Infinity", "1e400", str(10**40), '"12"', "[1]", "{}", "true"]
HOSTILE_TEXT = [
    "<script>alert('x')</script>",
    "<img src=x onerror=alert(1)>",
    "'); DROP TABLE patient; --",
    "Robert'); DELETE FROM audit_event; --",
]


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def numeric_fields(client: TestClient, schema_name: str) -> list[str]:
    schemas = client.get("/api/openapi.json").json()["components"]["schemas"]
    out = []
    for name, prop in schemas[schema_name]["properties"].items():
        types = {prop.get("type")} | {p.get("type") for p in prop.get("anyOf", [])}
        if types & {"integer", "number"}:
            out.append(name)
    return out


def raw_request(
    client: TestClient, method: str, url: str, body: str, headers: dict[str, str]
) -> Any:
    return client.request(
        method, url, content=body, headers={**headers, "content-type": "application/json"}
    )


def _count(client: TestClient, clinic: Clinic) -> tuple[int, int, int]:
    from sqlalchemy import func, select

    from backend.assessments.models import AssessmentVersion
    from backend.db import get_sessionmaker
    from backend.patients.models import Patient
    from backend.sessions.models import RehabSession

    with get_sessionmaker()() as db:
        return tuple(  # type: ignore[return-value]
            db.scalar(select(func.count()).select_from(m)) or 0
            for m in (Patient, AssessmentVersion, RehabSession)
        )


def test_every_numeric_field_refuses_nan_infinity_huge_and_wrong_types(
    app_client: TestClient, clinic: Clinic
) -> None:
    t = clinic.a.therapist
    pid = clinic.a.patient["id"]
    before = _count(app_client, clinic)
    patient_fields = numeric_fields(app_client, "PatientCreate")
    assert {"height_m", "mass_kg", "max_pulse_width_us", "hand_length_m"} <= set(patient_fields)
    update_fields = numeric_fields(app_client, "PatientUpdate")
    protocol = {p["kind"]: p for p in app_client.get("/api/protocols", headers=t).json()["data"]}[
        "exo3d_fes"
    ]
    protocol_fields = [
        k
        for k, v in protocol["json_schema"]["properties"].items()
        if v.get("type") in ("integer", "number")
    ]
    checked = 0
    for bad in BAD_NUMBERS:
        for field in patient_fields:
            body = f'{{"code": "H-1", "affected_side": "left", "{field}": {bad}}}'
            r = raw_request(app_client, "POST", "/api/patients", body, t)
            assert r.status_code == 422, (field, bad, r.text)
            checked += 1
        for field in update_fields:
            r = raw_request(app_client, "PATCH", f"/api/patients/{pid}", f'{{"{field}": {bad}}}', t)
            assert r.status_code == 422, (field, bad, r.text)
            checked += 1
        for field in protocol_fields:
            body = f'{{"patient_id": {pid}, "kind": "exo3d_fes", "protocol": {{"{field}": {bad}}}}}'
            r = raw_request(app_client, "POST", "/api/sessions", body, t)
            assert r.status_code == 422, (field, bad, r.text)
            checked += 1
        body = f'{{"patient_id": {bad}, "kind": "exo3d_fes"}}'
        assert raw_request(app_client, "POST", "/api/sessions", body, t).status_code == 422
        items = dict(fma_items(1))
        import json

        text = json.dumps(items).replace('"D.time": 1', f'"D.time": {bad}')
        body = (
            '{"instrument": "fmaue", "assessed_on": "2026-01-01", "assessor": "X", '
            f'"phase": "interim", "arm": "left", "items": {text}}}'
        )
        r = raw_request(app_client, "POST", f"/api/patients/{pid}/assessments", body, t)
        assert r.status_code == 422, (bad, r.text)
        for q in ("limit", "offset"):
            r = app_client.get("/api/patients", params={q: bad}, headers=t)
            assert r.status_code == 422, (q, bad)
        checked += 3
    for url in (f"/api/patients/{bad}" for bad in ("NaN", "1e400", str(10**40), "-1", "x")):
        assert app_client.get(url, headers=t).status_code == 422, url
    assert _count(app_client, clinic) == before
    after = app_client.get(f"/api/patients/{pid}", headers=t).json()
    assert after == {**clinic.a.patient, "notes": after["notes"]}
    assert checked > 100


@pytest.mark.parametrize("text", HOSTILE_TEXT)
def test_script_and_sql_text_is_stored_verbatim(
    app_client: TestClient, clinic: Clinic, text: str
) -> None:
    t = clinic.a.therapist
    pid = clinic.a.patient["id"]
    r = app_client.patch(f"/api/patients/{pid}", json={"notes": text}, headers=t)
    assert r.status_code == 200 and r.json()["notes"] == text
    assert app_client.get(f"/api/patients/{pid}", headers=t).json()["notes"] == text
    r = app_client.post(
        f"/api/patients/{pid}/assessments",
        json={
            "instrument": "fmaue",
            "assessed_on": "2026-01-02",
            "assessor": text[:120],
            "phase": "interim",
            "arm": "left",
            "items": fma_items(0),
            "notes": text,
        },
        headers=t,
    )
    assert r.status_code == 201 and r.json()["assessor"] == text[:120]
    assert app_client.get("/api/patients", params={"q": "'; --"}, headers=t).json()["count"] == 0
    assert app_client.get("/api/patients", headers=t).json()["count"] == 1
