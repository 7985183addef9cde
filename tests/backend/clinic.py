"""Test data: two sites with users of every role, and one patient, assessment and session
in each site (factories shared by the access, audit and assessment tests)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from fastapi.testclient import TestClient

from backend.assessments.instruments import ARAT, FMAUE
from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD

PASSWORD = "clinic-password-1"


def bearer(client: TestClient, email: str, password: str = PASSWORD) -> dict[str, str]:
    r = client.post("/api/auth/login", json={"email": email, "password": password})
    assert r.status_code == 200, r.text
    client.cookies.clear()
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def fma_items(value: int = 2) -> dict[str, int]:
    """Every FMA-UE item at ``value`` (reflex items 0 or 2: 2; A.V 0 unless A.IV is full)."""
    items = {i.key: value if value in i.allowed else max(i.allowed) for i in FMAUE.items}
    if value != 2:
        items["A.V.normal_reflex_activity"] = 0
    return items


def arat_items(value: int = 3) -> dict[str, int]:
    return {i.key: value for i in ARAT.items}


@dataclass
class SiteData:
    site_id: int
    code: str
    therapist: dict[str, str]
    researcher: dict[str, str]
    patient: dict[str, Any]
    assessment: dict[str, Any]
    session: dict[str, Any]
    users: dict[str, int] = field(default_factory=dict)


@dataclass
class Clinic:
    admin: dict[str, str]
    a: SiteData
    b: SiteData
    researcher_ab: dict[str, str]


def _site(client: TestClient, admin: dict[str, str], code: str) -> SiteData:
    site = client.post("/api/sites", json={"code": code, "name": f"Clinic {code}"}, headers=admin)
    assert site.status_code == 201, site.text
    site_id = site.json()["id"]
    users: dict[str, int] = {}
    for role in ("therapist", "researcher"):
        email = f"{role}.{code.lower()}@example.org"
        r = client.post(
            "/api/users",
            json={"email": email, "password": PASSWORD, "role": role, "site_id": site_id},
            headers=admin,
        )
        assert r.status_code == 201, r.text
        users[role] = r.json()["id"]
    therapist = bearer(client, f"therapist.{code.lower()}@example.org")
    researcher = bearer(client, f"researcher.{code.lower()}@example.org")
    patient = client.post(
        "/api/patients",
        json={
            "code": f"SECRET-{code}",
            "affected_side": "left",
            "notes": f"private note of {code}",
            "height_m": 1.75,
            "max_pulse_width_us": 200,
        },
        headers=therapist,
    )
    assert patient.status_code == 201, patient.text
    pid = patient.json()["id"]
    assessment = client.post(
        f"/api/patients/{pid}/assessments",
        json={
            "instrument": "fmaue",
            "assessed_on": "2026-01-05",
            "assessor": "TA",
            "phase": "baseline",
            "arm": "left",
            "items": fma_items(1),
        },
        headers=therapist,
    )
    assert assessment.status_code == 201, assessment.text
    session = client.post(
        "/api/sessions", json={"patient_id": pid, "kind": "exo3d_fes"}, headers=therapist
    )
    assert session.status_code == 201, session.text
    return SiteData(
        site_id=site_id,
        code=code,
        therapist=therapist,
        researcher=researcher,
        patient=patient.json(),
        assessment=assessment.json(),
        session=session.json(),
        users=users,
    )


def make_clinic(client: TestClient) -> Clinic:
    admin = bearer(client, ADMIN_EMAIL, ADMIN_PASSWORD)
    a = _site(client, admin, "A")
    b = _site(client, admin, "B")
    r = client.post(
        "/api/users",
        json={
            "email": "researcher.ab@example.org",
            "password": PASSWORD,
            "role": "researcher",
            "site_id": a.site_id,
            "granted_site_ids": [b.site_id],
        },
        headers=admin,
    )
    assert r.status_code == 201, r.text
    return Clinic(admin=admin, a=a, b=b, researcher_ab=bearer(client, "researcher.ab@example.org"))
