"""Patient records: segment lengths derived from height or population means and marked
estimated, the stimulation limit clipping a session's protocol, codes unique per site,
archiving, and `rehab create-user --site`."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.backend.clinic import Clinic, bearer, make_clinic


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def test_segments_are_derived_from_height_and_marked_estimated(
    app_client: TestClient, clinic: Clinic
) -> None:
    t = clinic.a.therapist
    p = app_client.post(
        "/api/patients", json={"code": "H175", "affected_side": "left", "height_m": 1.75}, headers=t
    ).json()
    assert p["upper_arm_length_m"] == pytest.approx(0.186 * 1.75, abs=1e-4)
    assert p["forearm_length_m"] == pytest.approx(0.146 * 1.75, abs=1e-4)
    assert p["hand_length_m"] == pytest.approx(0.108 * 1.75, abs=1e-4)
    assert p["upper_arm_estimated"] and p["forearm_estimated"] and p["hand_estimated"]
    unknown = app_client.post(
        "/api/patients", json={"code": "NONE", "affected_side": "left"}, headers=t
    ).json()
    assert unknown["upper_arm_length_m"] == pytest.approx(0.186 * 1.70, abs=1e-4)
    assert unknown["upper_arm_estimated"] is True


def test_measured_segments_stay_and_estimated_ones_follow_height(
    app_client: TestClient, clinic: Clinic
) -> None:
    t = clinic.a.therapist
    p = app_client.post(
        "/api/patients",
        json={"code": "MEAS", "affected_side": "right", "upper_arm_length_m": 0.33},
        headers=t,
    ).json()
    assert p["upper_arm_length_m"] == 0.33 and p["upper_arm_estimated"] is False
    r = app_client.patch(f"/api/patients/{p['id']}", json={"height_m": 1.9}, headers=t).json()
    assert r["upper_arm_length_m"] == 0.33
    assert r["forearm_length_m"] == pytest.approx(0.146 * 1.9, abs=1e-4)
    r = app_client.patch(
        f"/api/patients/{p['id']}", json={"upper_arm_length_m": None}, headers=t
    ).json()
    assert r["upper_arm_estimated"] is True
    assert r["upper_arm_length_m"] == pytest.approx(0.186 * 1.9, abs=1e-4)


def test_the_patient_limit_clips_the_protocol_pulse_width(
    app_client: TestClient, clinic: Clinic
) -> None:
    t = clinic.a.therapist
    pid = clinic.a.patient["id"]  # max_pulse_width_us 200
    r = app_client.post(
        "/api/patients",
        json={"code": "PW", "affected_side": "left", "max_pulse_width_us": 301},
        headers=t,
    )
    assert r.status_code == 422 and "max_pulse_width_us" in r.text
    s = app_client.post(
        "/api/sessions",
        json={"patient_id": pid, "kind": "exo3d_fes", "protocol": {"max_pulse_width_us": 280}},
        headers=t,
    ).json()
    assert s["protocol"]["max_pulse_width_us"] == 200
    events = app_client.get(f"/api/sessions/{s['id']}/events", headers=t).json()["data"]
    assert any(e["kind"] == "pulse_width_clipped" and "280" in e["detail"] for e in events)
    low = app_client.post(
        "/api/sessions",
        json={"patient_id": pid, "kind": "exo3d_fes", "protocol": {"max_pulse_width_us": 150}},
        headers=t,
    ).json()
    assert low["protocol"]["max_pulse_width_us"] == 150


def test_codes_are_unique_within_a_site_only(app_client: TestClient, clinic: Clinic) -> None:
    body = {"code": "SAME", "affected_side": "left"}
    assert (
        app_client.post("/api/patients", json=body, headers=clinic.a.therapist).status_code == 201
    )
    assert (
        app_client.post("/api/patients", json=body, headers=clinic.b.therapist).status_code == 201
    )
    assert (
        app_client.post("/api/patients", json=body, headers=clinic.a.therapist).status_code == 409
    )


def test_archive_instead_of_delete(app_client: TestClient, clinic: Clinic) -> None:
    t = clinic.a.therapist
    pid = clinic.a.patient["id"]
    assert app_client.post(f"/api/patients/{pid}/archive", headers=t).status_code == 200
    assert app_client.get("/api/patients", headers=t).json()["count"] == 0
    archived = app_client.get("/api/patients", params={"archived": True}, headers=t).json()
    assert [p["id"] for p in archived["data"]] == [pid]
    assert app_client.get(f"/api/patients/{pid}", headers=t).status_code == 200
    assert (
        app_client.patch(f"/api/patients/{pid}", json={"notes": "x"}, headers=t).status_code == 409
    )
    r = app_client.post("/api/sessions", json={"patient_id": pid, "kind": "exo3d_fes"}, headers=t)
    assert r.status_code == 409
    assert app_client.post(f"/api/patients/{pid}/archive", headers=t).status_code == 409


def test_create_user_cli_puts_the_user_in_the_named_site(
    app_client: TestClient,
    clinic: Clinic,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import io

    from backend.cli import main

    args = ["create-user", "--email", "cli@b.org", "--password-stdin"]
    monkeypatch.setattr("sys.stdin", io.StringIO("cli-password-1\n"))
    assert main([*args, "--role", "therapist", "--site", "nowhere"]) == 2
    assert "no site" in capsys.readouterr().err
    monkeypatch.setattr("sys.stdin", io.StringIO("cli-password-1\n"))
    assert main([*args, "--role", "therapist", "--site", "B"]) == 0
    h = bearer(app_client, "cli@b.org", "cli-password-1")
    codes = [p["code"] for p in app_client.get("/api/patients", headers=h).json()["data"]]
    assert codes == ["SECRET-B"]
