"""The patient page in Chromium: its tabs follow the WAI-ARIA tabs pattern (one tab stop,
arrows, Home and End), progress at a glance comes first, the sessions tab shows the
adherence week by week and the times in the site's time zone with its name, and every
export button downloads a non-empty file of its type. axe-core on every tab."""

from __future__ import annotations

import io
import json
import zipfile
from datetime import datetime
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import pytest

from tests.conftest import Server, wait_for
from tests.e2e.conftest import axe_violations, chromium, login, patient_tab, require_dashboard

pytestmark = pytest.mark.e2e

ZONE = "Pacific/Auckland"  # far from the browser's and the server's UTC


def _completed_session(c: Any, patient_id: int) -> int:
    protocol = {"trials": 1, "tasks": [{"angle_deg": 20, "speed": "fast"}], "rest_s": 0}
    body = {"patient_id": patient_id, "kind": "planar_fes", "pacing": "batch", "protocol": protocol}
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    sid = int(r.json()["id"])
    wait_for(
        lambda: c.get(f"/api/sessions/{sid}").json()["status"] in ("completed", "failed"),
        timeout=300,
        what="the planar_fes session to finish",
    )
    assert c.get(f"/api/sessions/{sid}").json()["status"] == "completed"
    return sid


def _selected(page: Any) -> str:
    tab = page.locator("[role=tab][aria-selected=true]")
    assert tab.count() == 1
    return str(tab.get_attribute("id")).removeprefix("tab-")


def _focused(page: Any) -> str:
    return str(page.evaluate("() => document.activeElement?.id ?? ''")).removeprefix("tab-")


def test_patient_page_tabs_adherence_zone_and_every_export(server: Server, tmp_path: Path) -> None:
    require_dashboard()
    c = server.client()
    me = c.get("/api/auth/me").json()
    r = c.patch(f"/api/sites/{me['site_id']}", json={"time_zone": ZONE})
    assert r.status_code == 200, r.text
    r = c.post("/api/patients", json={"code": "TABS-1", "affected_side": "left"})
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    sid = _completed_session(c, pid)
    created = datetime.fromisoformat(c.get(f"/api/sessions/{sid}").json()["created_at"])
    local = created.astimezone(ZoneInfo(ZONE))

    with chromium(accept_downloads=True, viewport={"width": 1400, "height": 1000}) as ctx:
        page = ctx.new_page()
        page.set_default_timeout(60_000)
        login(page, server.base_url)
        page.goto(f"{server.base_url}/patients/{pid}")
        checked: dict[str, list[Any]] = {}

        # progress at a glance first; one tab stop; arrows, Home and End move and select
        tabs = page.locator("[role=tablist] [role=tab]")
        tabs.first.wait_for()
        names = [str(t.get_attribute("id")).removeprefix("tab-") for t in tabs.all()]
        assert names == ["progress", "sessions", "assessments", "exports", "start"]
        assert _selected(page) == "progress"
        assert [t.get_attribute("tabindex") for t in tabs.all()] == ["0", "-1", "-1", "-1", "-1"]
        page.get_by_test_id("progress-panel").wait_for()
        assert not page.get_by_test_id("patient-panel-sessions").is_visible()
        tabs.first.focus()
        for key, want in (
            ("ArrowRight", "sessions"),
            ("ArrowRight", "assessments"),
            ("End", "start"),
            ("ArrowRight", "progress"),  # wraps
            ("ArrowLeft", "start"),
            ("Home", "progress"),
        ):
            page.keyboard.press(key)
            page.wait_for_selector(f"#tab-{want}[aria-selected=true]")
            assert (_selected(page), _focused(page)) == (want, want), key
            assert page.get_by_test_id(f"patient-panel-{want}").is_visible()
        checked["progress"] = axe_violations(page)

        # sessions: adherence week by week, times in the site's zone with its name
        patient_tab(page, "sessions")
        assert "tab=sessions" in page.url  # a link opens the tab
        assert ZONE in page.get_by_test_id("sessions-zone").inner_text()
        week = page.get_by_test_id("adherence-week")
        week.first.wait_for()
        assert week.count() == 1
        monday = local.date().toordinal() - local.weekday()
        assert datetime.fromordinal(monday).strftime("%Y-%m-%d") in week.inner_text()
        assert "1 of 1 (100 %)" in week.inner_text()
        assert ZONE in page.get_by_test_id("adherence-weeks").inner_text()
        row = page.get_by_test_id("session-row").first.inner_text()
        # the session's time, in Auckland, and the zone's offset
        offset = local.utcoffset()
        assert offset is not None
        assert f"{local:%d/%m/%Y, %H:%M:%S} GMT+{offset.seconds // 3600}" in row, row
        page.get_by_test_id("patient-unassisted").wait_for()
        page.screenshot(path=str(tmp_path / "patient_sessions.png"), full_page=True)
        checked["sessions"] = axe_violations(page)

        patient_tab(page, "assessments")
        checked["assessments"] = axe_violations(page)
        patient_tab(page, "start")
        page.get_by_test_id("session-start").wait_for()
        checked["start"] = axe_violations(page)

        # every export button downloads a non-empty file of its type
        patient_tab(page, "exports")
        page.screenshot(path=str(tmp_path / "patient_exports.png"))
        checked["exports"] = axe_violations(page)
        files: dict[str, bytes] = {}
        for test_id, suffix in (
            ("report-pdf", ".pdf"),
            ("trials-csv", ".csv"),
            ("fhir-bundle", ".json"),
            ("research-zip", ".zip"),
            ("timeseries-mat", ".mat"),
        ):
            with page.expect_download() as download:
                page.get_by_test_id(test_id).click()
            saved = tmp_path / download.value.suggested_filename
            download.value.save_as(saved)
            assert saved.suffix == suffix, (test_id, saved.name)
            files[test_id] = saved.read_bytes()
            assert files[test_id], test_id

    # a researcher: no start form, the exports say they are pseudonymised, and the
    # server wrote the download so (its audit event)
    email, password = "researcher.tabs@example.org", "researcher-password-1"
    body = {
        "email": email,
        "password": password,
        "role": "researcher",
        "site_id": me["site_id"],
        "granted_site_ids": [],
    }
    r = c.post("/api/users", json=body)
    assert r.status_code == 201, r.text
    with chromium(accept_downloads=True) as ctx:
        page = ctx.new_page()
        page.set_default_timeout(60_000)
        page.goto(f"{server.base_url}/login")
        page.get_by_test_id("login-email").fill(email)
        page.get_by_test_id("login-password").fill(password)
        page.get_by_test_id("login-submit").click()
        page.get_by_test_id("user-email").wait_for()
        page.goto(f"{server.base_url}/patients/{pid}?tab=exports")
        page.get_by_test_id("exports-pseudonymised").wait_for()
        assert page.get_by_test_id("patient-tab-start").count() == 0
        with page.expect_download() as download:
            page.get_by_test_id("research-zip").click()
        assert Path(download.value.path()).stat().st_size > 0
    events = c.get("/api/audit", params={"action": "export"}).json()["data"]
    mine = [e for e in events if e["user_email"] == email]
    assert mine and mine[0]["new"]["pseudonymised"] is True, mine

    assert files["report-pdf"][:5] == b"%PDF-"
    header = files["trials-csv"].decode().splitlines()[0].split(",")
    assert "session_id" in header or "session" in header, header
    assert len(files["trials-csv"].decode().splitlines()) >= 2  # the session's trials
    bundle = json.loads(files["fhir-bundle"])
    assert bundle["resourceType"] == "Bundle" and bundle["entry"]
    with zipfile.ZipFile(io.BytesIO(files["research-zip"])) as z:
        assert any(n.endswith(".csv") for n in z.namelist()), z.namelist()
    assert files["timeseries-mat"][:10] == b"MATLAB 5.0"

    bad = {name: v for name, v in checked.items() if v}
    assert not bad, bad
