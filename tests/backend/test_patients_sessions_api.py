"""Patients and sessions through the API: success, not found, not permitted, bad input."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient

from tests.backend.test_auth import login


@pytest.fixture
def admin(app_client: TestClient) -> TestClient:
    token = login(app_client)
    app_client.cookies.clear()
    app_client.headers["Authorization"] = f"Bearer {token}"
    return app_client


def make_patient(client: TestClient, code: str = "P-001") -> dict:  # type: ignore[type-arg]
    r = client.post(
        "/api/patients",
        json={
            "code": code,
            "affected_side": "right",
            "birth_year": 1958,
            "stroke_date": "2024-03-01",
            "upper_arm_length_m": 0.31,
            "forearm_length_m": 0.26,
        },
    )
    assert r.status_code == 201, r.text
    return dict(r.json())


def test_patient_create_read_list_search_update(admin: TestClient) -> None:
    p = make_patient(admin, "ABC-1")
    make_patient(admin, "XYZ-2")
    assert admin.get(f"/api/patients/{p['id']}").json()["forearm_length_m"] == 0.26
    listed = admin.get("/api/patients", params={"q": "abc"}).json()
    assert listed["count"] == 1 and listed["data"][0]["code"] == "ABC-1"
    page = admin.get("/api/patients", params={"limit": 1, "offset": 1}).json()
    assert page["count"] == 2 and [x["code"] for x in page["data"]] == ["XYZ-2"]
    r = admin.patch(f"/api/patients/{p['id']}", json={"forearm_length_m": 0.28})
    assert r.status_code == 200 and r.json()["forearm_length_m"] == 0.28


def test_patient_code_must_be_unique(admin: TestClient) -> None:
    make_patient(admin, "DUP")
    r = admin.post("/api/patients", json={"code": "DUP", "affected_side": "left"})
    assert r.status_code == 409 and "DUP" in r.json()["detail"]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("affected_side", "middle"),
        ("upper_arm_length_m", -0.3),
        ("upper_arm_length_m", 5),
        ("forearm_length_m", "long"),
        ("birth_year", 1492),
        ("code", ""),
        ("code", "x" * 41),
        ("site_id", 3),
        ("stroke_date", "2999-01-01"),
    ],
)
def test_bad_patient_input_is_a_422_naming_the_field(
    admin: TestClient, field: str, value: object
) -> None:
    body = {"code": "P-BAD", "affected_side": "left", field: value}
    r = admin.post("/api/patients", json=body)
    assert r.status_code == 422, r.text
    assert any(field in e["loc"] for e in r.json()["errors"]), r.text
    assert admin.get("/api/patients").json()["count"] == 0


def test_nan_and_infinity_are_refused(admin: TestClient) -> None:
    for bad in (math.nan, math.inf):
        r = admin.post(
            "/api/patients",
            content=f'{{"code": "N", "affected_side": "left", "forearm_length_m": {bad}}}'.replace(
                "nan", "NaN"
            ).replace("inf", "Infinity"),
            headers={"content-type": "application/json"},
        )
        assert r.status_code == 422


def test_unknown_patient_and_session_are_404(admin: TestClient) -> None:
    assert admin.get("/api/patients/999").status_code == 404
    assert admin.get("/api/sessions/999").status_code == 404
    assert admin.get("/api/sessions/999/trials").status_code == 404
    r = admin.post("/api/sessions", json={"patient_id": 999, "kind": "exo3d_fes"})
    assert r.status_code == 404


def test_protocol_catalog_lists_exo3d_fes_with_defaults(admin: TestClient) -> None:
    kinds = {p["kind"]: p for p in admin.get("/api/protocols").json()["data"]}
    exo = kinds["exo3d_fes"]
    assert exo["defaults"]["trials"] >= 1
    assert "trials" in exo["json_schema"]["properties"]
    for name, prop in exo["json_schema"]["properties"].items():
        assert "default" in prop, f"{name} has no documented default"


def test_session_is_created_queued_and_listed_for_its_patient(admin: TestClient) -> None:
    p = make_patient(admin)
    r = admin.post(
        "/api/sessions",
        json={
            "patient_id": p["id"],
            "kind": "exo3d_fes",
            "pacing": "batch",
            "protocol": {"trials": 3},
        },
    )
    assert r.status_code == 201, r.text
    s = r.json()
    assert s["status"] == "queued" and s["trials_total"] == 3 and s["trials_done"] == 0
    assert s["protocol"]["trials"] == 3 and "reach_fraction" in s["protocol"]
    listed = admin.get(f"/api/patients/{p['id']}/sessions").json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == s["id"]
    assert admin.get(f"/api/sessions/{s['id']}/trials").json() == {"data": [], "count": 0}


@pytest.mark.parametrize(
    ("protocol", "field"),
    [
        ({"trials": 0}, "trials"),
        ({"trials": 10_000}, "trials"),
        ({"trials": "five"}, "trials"),
        ({"bogus": 1}, "bogus"),
        ({"max_pulse_width_us": 400}, "max_pulse_width_us"),
        ({"reach_fraction": 2.0}, "reach_fraction"),
    ],
)
def test_bad_protocol_is_a_422_naming_the_field(
    admin: TestClient,
    protocol: dict,
    field: str,  # type: ignore[type-arg]
) -> None:
    p = make_patient(admin)
    r = admin.post(
        "/api/sessions", json={"patient_id": p["id"], "kind": "exo3d_fes", "protocol": protocol}
    )
    assert r.status_code == 422
    locs = [e["loc"] for e in r.json()["errors"]]
    assert any(loc[:2] == ["body", "protocol"] and field in loc for loc in locs), locs


def test_unknown_kind_and_pacing_are_422(admin: TestClient) -> None:
    p = make_patient(admin)
    r = admin.post("/api/sessions", json={"patient_id": p["id"], "kind": "teleport"})
    assert r.status_code == 422 and "teleport" in r.json()["errors"][0]["msg"]
    assert r.json()["errors"][0]["loc"] == ["body", "kind"]
    r = admin.post(
        "/api/sessions", json={"patient_id": p["id"], "kind": "exo3d_fes", "pacing": "warp"}
    )
    assert r.status_code == 422


def test_control_commands_that_do_not_fit_a_queued_session(admin: TestClient) -> None:
    p = make_patient(admin)
    s = admin.post("/api/sessions", json={"patient_id": p["id"], "kind": "exo3d_fes"}).json()
    for command in ("pause", "resume", "reset"):
        r = admin.post(f"/api/sessions/{s['id']}/control", json={"command": command})
        assert r.status_code == 409 and "queued" in r.json()["detail"], command
    r = admin.post(f"/api/sessions/{s['id']}/control", json={"command": "fly"})
    assert r.status_code == 422
    r = admin.post(f"/api/sessions/{s['id']}/control", json={"command": "stop"})
    assert r.status_code == 200 and r.json()["status"] == "stopped"
    r = admin.post(f"/api/sessions/{s['id']}/control", json={"command": "resume"})
    assert r.status_code == 409 and "ended" in r.json()["detail"]


def test_an_estop_of_a_queued_session_is_never_refused_it_ends_the_session(
    admin: TestClient,
) -> None:
    p = make_patient(admin)
    s = admin.post("/api/sessions", json={"patient_id": p["id"], "kind": "exo3d_fes"}).json()
    r = admin.post(f"/api/sessions/{s['id']}/control", json={"command": "estop"})
    assert r.status_code == 200 and r.json()["status"] == "stopped"
    events = admin.get(f"/api/sessions/{s['id']}/events").json()["data"]
    assert [e["kind"] for e in events][-1] == "estop"
    assert events[-1]["detail"] == "e-stop before the start"
    r = admin.post(f"/api/sessions/{s['id']}/control", json={"command": "estop"})
    assert r.status_code == 409 and "ended" in r.json()["detail"]


def test_researcher_can_read_but_not_create_or_control(admin: TestClient) -> None:
    from backend.auth.service import create_user
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        create_user(db=db, email="r@example.org", password="research-pw-1", role="researcher")
    p = make_patient(admin)
    s = admin.post("/api/sessions", json={"patient_id": p["id"], "kind": "exo3d_fes"}).json()
    token = login(admin, "r@example.org", "research-pw-1")
    admin.cookies.clear()
    auth = {"Authorization": f"Bearer {token}"}
    assert admin.get(f"/api/patients/{p['id']}", headers=auth).status_code == 200
    assert (
        admin.post(
            "/api/patients", json={"code": "R1", "affected_side": "left"}, headers=auth
        ).status_code
        == 403
    )
    assert (
        admin.post(
            "/api/sessions", json={"patient_id": p["id"], "kind": "exo3d_fes"}, headers=auth
        ).status_code
        == 403
    )
    assert (
        admin.post(
            f"/api/sessions/{s['id']}/control", json={"command": "stop"}, headers=auth
        ).status_code
        == 403
    )
