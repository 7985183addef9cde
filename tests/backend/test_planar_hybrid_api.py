"""planar_hybrid sessions through the API: bad protocols are 422s that say what is wrong,
and a batch session runs end to end through the real worker with its trials committed."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.backend.test_auth import login
from tests.backend.test_patients_sessions_api import make_patient
from tests.conftest import Server, wait_for


@pytest.fixture
def admin(app_client: TestClient) -> TestClient:
    token = login(app_client)
    app_client.cookies.clear()
    app_client.headers["Authorization"] = f"Bearer {token}"
    return app_client


def _create(client: TestClient, patient_id: int, protocol: dict[str, object]) -> object:
    return client.post(
        "/api/sessions",
        json={
            "patient_id": patient_id,
            "kind": "planar_hybrid",
            "pacing": "batch",
            "protocol": protocol,
        },
    )


@pytest.mark.parametrize(
    ("protocol", "field", "words"),
    [
        ({"trajectory": "spiral"}, "trajectory", "figure_eight"),
        ({"load_n": -1.0}, "load_n", "greater than or equal to 0"),
        ({"trials": 0}, "trials", "greater than or equal to 1"),
        ({"trials": 10000}, "trials", "less than or equal to 100"),
        ({"controller": "pid"}, "controller", "fuzzy"),
        ({"mode": "sleepy"}, "mode", "active"),
        ({"max_speed_m_s": 5.0}, "max_speed_m_s", "less than or equal to 1"),
        ({"paper": 1}, "paper", "Extra inputs"),
    ],
)
def test_bad_planar_hybrid_protocol_is_a_422_that_says_what_is_wrong(
    admin: TestClient, protocol: dict[str, object], field: str, words: str
) -> None:
    p = make_patient(admin)
    r = _create(admin, p["id"], protocol)
    assert r.status_code == 422, r.text  # type: ignore[attr-defined]
    errors = r.json()["errors"]  # type: ignore[attr-defined]
    assert any(field in err["loc"] and words in err["msg"] for err in errors), errors
    assert admin.get(f"/api/patients/{p['id']}/sessions").json()["count"] == 0


def test_nan_load_is_a_422(admin: TestClient) -> None:
    p = make_patient(admin)
    body = (
        f'{{"patient_id": {p["id"]}, "kind": "planar_hybrid", "pacing": "batch",'
        ' "protocol": {"load_n": NaN}}'
    )
    r = admin.post("/api/sessions", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert "load_n" in str(r.json()["errors"]) or "NaN" in str(r.json()["errors"])


def test_protocol_catalog_lists_planar_hybrid_with_documented_defaults(admin: TestClient) -> None:
    kinds = {p["kind"]: p for p in admin.get("/api/protocols").json()["data"]}
    hybrid = kinds["planar_hybrid"]
    assert hybrid["defaults"]["trajectory"] == "left_oblique"
    assert hybrid["defaults"]["load_n"] == 10.0
    for name, prop in hybrid["json_schema"]["properties"].items():
        assert "default" in prop and "description" in prop, name


def test_batch_planar_hybrid_session_runs_through_the_worker(server: Server) -> None:
    c = server.client()
    r = c.post("/api/patients", json={"code": "PH-BATCH", "affected_side": "right"})
    assert r.status_code == 201, r.text
    r = c.post(
        "/api/sessions",
        json={
            "patient_id": r.json()["id"],
            "kind": "planar_hybrid",
            "pacing": "batch",
            "protocol": {"trials": 2, "trajectory": "straight", "mode": "active"},
        },
    )
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    done = wait_for(
        lambda: (
            (s := c.get(f"/api/sessions/{sid}").json())["status"] in ("completed", "failed") and s
        ),
        what="planar_hybrid session end",
    )
    assert done["status"] == "completed", done
    trials = c.get(f"/api/sessions/{sid}/trials").json()
    assert trials["count"] == 2
    first = trials["data"][0]
    assert first["error_unit"] == "cm"
    assert first["metrics"]["max_path_error_cm"] < 1.25
    assert first["metrics"]["mean_tangential_force_n"] < -9.0
    samples = c.get(f"/api/sessions/{sid}/trials/0/samples").json()
    assert "force_t_n" in str(samples) and "path_error_cm" in str(samples)
