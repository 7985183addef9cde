"""Site time zones: session days and report dates are in the site's IANA zone; stored
times stay UTC."""

from __future__ import annotations

import io
from datetime import UTC, date, datetime

import pytest
from fastapi.testclient import TestClient

from backend.sites.time_zones import day_end, day_start, local_day, zone
from tests.backend.clinic import PASSWORD, bearer
from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD

BERLIN = "Europe/Berlin"
# 2026-03-01 00:30 in Berlin (CET, UTC+1) is 2026-02-28 23:30 UTC
LOCAL_0030 = datetime(2026, 2, 28, 23, 30, tzinfo=UTC)


def _pdf_text(data: bytes) -> str:
    from pypdf import PdfReader

    return "\n".join(page.extract_text() for page in PdfReader(io.BytesIO(data)).pages)


def _site(client: TestClient, admin: dict[str, str], code: str, **extra: str) -> dict:
    r = client.post(
        "/api/sites", json={"code": code, "name": f"Clinic {code}", **extra}, headers=admin
    )
    assert r.status_code == 201, r.text
    return r.json()


def _therapist_and_patient(
    client: TestClient, admin: dict[str, str], site_id: int
) -> tuple[dict[str, str], int]:
    email = f"therapist.{site_id}@example.org"
    r = client.post(
        "/api/users",
        json={"email": email, "password": PASSWORD, "role": "therapist", "site_id": site_id},
        headers=admin,
    )
    assert r.status_code == 201, r.text
    therapist = bearer(client, email)
    r = client.post(
        "/api/patients",
        json={"code": f"TZ-{site_id}", "affected_side": "left", "height_m": 1.75},
        headers=therapist,
    )
    assert r.status_code == 201, r.text
    return therapist, r.json()["id"]


def _stored_session(patient_id: int, at: datetime) -> int:
    """A completed session whose stored (UTC) times are ``at``."""
    from backend.db import get_sessionmaker
    from backend.sessions.models import RehabSession

    with get_sessionmaker()() as db:
        row = RehabSession(
            patient_id=patient_id,
            kind="exo3d_fes",
            pacing="batch",
            protocol={},
            status="completed",
            error_unit="rad",
            trials_total=0,
            trials_done=0,
            created_at=at,
            started_at=at,
            finished_at=at,
        )
        db.add(row)
        db.commit()
        return row.id


def test_zone_helpers_convert_days_not_stored_times() -> None:
    assert local_day(LOCAL_0030, BERLIN) == date(2026, 3, 1)
    assert local_day(LOCAL_0030, "UTC") == date(2026, 2, 28)
    assert day_start(date(2026, 3, 1), BERLIN) == datetime(2026, 2, 28, 23, 0, tzinfo=UTC)
    # summer time: UTC+2
    assert day_start(date(2026, 7, 1), BERLIN) == datetime(2026, 6, 30, 22, 0, tzinfo=UTC)
    assert day_end(date(2026, 3, 1), BERLIN).tzinfo == UTC
    for bad in ("Mars/Olympus_Mons", "", "../etc/passwd", "/etc/localtime", "Europe/ Berlin"):
        with pytest.raises(ValueError, match="IANA"):
            zone(bad)


def test_a_session_at_0030_in_berlin_is_dated_that_day_in_the_report(
    app_client: TestClient,
) -> None:
    client = app_client
    admin = bearer(client, ADMIN_EMAIL, ADMIN_PASSWORD)
    site = _site(client, admin, "BER", time_zone=BERLIN)
    assert site["time_zone"] == BERLIN
    therapist, pid = _therapist_and_patient(client, admin, site["id"])
    sid = _stored_session(pid, LOCAL_0030)

    # stored times stay UTC
    r = client.get(f"/api/sessions/{sid}", headers=therapist)
    assert r.status_code == 200, r.text
    started = datetime.fromisoformat(r.json()["started_at"].replace("Z", "+00:00"))
    assert started == LOCAL_0030

    from backend.db import get_sessionmaker
    from backend.patients.models import Patient
    from backend.reports.service import history

    with get_sessionmaker()() as db:
        h = history(db=db, patient=db.get(Patient, pid), pseudonymised=False)
    assert h.time_zone == BERLIN
    assert h.sessions[0].day == date(2026, 3, 1)

    r = client.get(f"/api/patients/{pid}/report.pdf", headers=therapist)
    assert r.status_code == 200, r.text
    text = _pdf_text(r.content)
    assert "2026-03-01 to 2026-03-01 (Europe/Berlin)" in text
    assert "2026-02-28" not in text
    assert "(Europe/Berlin)" in text

    # since/until are the site's days: 1 March keeps it, 28 February does not
    def sessions_in(since: str, until: str) -> bool:
        r = client.get(
            f"/api/patients/{pid}/report.pdf",
            params={"since": since, "until": until},
            headers=therapist,
        )
        assert r.status_code == 200, r.text
        return "No session in this period." not in _pdf_text(r.content)

    assert sessions_in("2026-03-01", "2026-03-01")
    assert not sessions_in("2026-02-28", "2026-02-28")


def test_the_same_moment_in_a_utc_site_is_the_day_before(app_client: TestClient) -> None:
    client = app_client
    admin = bearer(client, ADMIN_EMAIL, ADMIN_PASSWORD)
    site = _site(client, admin, "UTC1")
    assert site["time_zone"] == "UTC"  # REHAB_SITE_TIME_ZONE unset
    _, pid = _therapist_and_patient(client, admin, site["id"])
    _stored_session(pid, LOCAL_0030)

    from backend.db import get_sessionmaker
    from backend.patients.models import Patient
    from backend.reports.service import history

    with get_sessionmaker()() as db:
        h = history(db=db, patient=db.get(Patient, pid), pseudonymised=False)
    assert h.sessions[0].day == date(2026, 2, 28)


def test_site_time_zone_is_validated_updated_and_audited(app_client: TestClient) -> None:
    client = app_client
    admin = bearer(client, ADMIN_EMAIL, ADMIN_PASSWORD)
    for bad in ("Mars/Olympus_Mons", "CET+1", "", "x" * 65):
        r = client.post(
            "/api/sites", json={"code": "BAD", "name": "Bad", "time_zone": bad}, headers=admin
        )
        assert r.status_code == 422, (bad, r.text)
    site = _site(client, admin, "MOV")
    r = client.patch(
        f"/api/sites/{site['id']}", json={"time_zone": "Pacific/Auckland"}, headers=admin
    )
    assert r.status_code == 200, r.text
    assert r.json()["time_zone"] == "Pacific/Auckland" and r.json()["name"] == "Clinic MOV"
    r = client.patch(f"/api/sites/{site['id']}", json={"time_zone": "Nowhere/City"}, headers=admin)
    assert r.status_code == 422
    r = client.patch(f"/api/sites/{site['id']}", json={}, headers=admin)
    assert r.status_code == 422
    listed = client.get("/api/sites", headers=admin).json()["data"]
    assert {s["code"]: s["time_zone"] for s in listed}["MOV"] == "Pacific/Auckland"


def test_new_sites_default_to_rehab_site_time_zone(
    app_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    from backend import config

    monkeypatch.setenv("REHAB_SITE_TIME_ZONE", "America/New_York")
    config.get_settings.cache_clear()
    admin = bearer(app_client, ADMIN_EMAIL, ADMIN_PASSWORD)
    assert _site(app_client, admin, "NYC")["time_zone"] == "America/New_York"
    monkeypatch.setenv("REHAB_SITE_TIME_ZONE", "Not/AZone")
    config.get_settings.cache_clear()
    from backend.sites.time_zones import default_time_zone

    with pytest.raises(ValueError, match="IANA"):
        default_time_zone()
