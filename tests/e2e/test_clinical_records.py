"""Clinical records in a real Chromium: hostile text is shown verbatim and stays inert;
an ARAT is entered by keyboard alone with the shortcut and the total updating."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import login, patient_tab

pytestmark = pytest.mark.e2e

HOSTILE = (
    '<img src=x onerror="window.__pwned=1"><script>window.__pwned=2</script>'
    "'); DROP TABLE patient; --"
)


def test_script_and_sql_text_is_shown_verbatim_and_inert(
    server: Server,
    browser: Any,
) -> None:
    c = server.client()
    r = c.post("/api/patients", json={"code": "XSS-1", "affected_side": "left", "notes": HOSTILE})
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    page = browser.new_page()
    page.set_default_timeout(60_000)
    dialogs: list[str] = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
    login(page, server.base_url)
    page.goto(f"{server.base_url}/patients/{pid}")
    notes = page.get_by_test_id("patient-notes")
    notes.wait_for()
    assert notes.inner_text() == HOSTILE
    assert notes.locator("img, script").count() == 0
    page.wait_for_timeout(500)
    assert page.evaluate("() => window.__pwned") is None
    assert dialogs == []
    assert c.get(f"/api/patients/{pid}").json()["notes"] == HOSTILE


def test_arat_is_entered_by_keyboard_with_the_shortcut_and_a_live_total(
    server: Server,
    browser: Any,
) -> None:
    c = server.client()
    pid = c.post("/api/patients", json={"code": "KBD-1", "affected_side": "right"}).json()["id"]
    page = browser.new_page()
    page.set_default_timeout(60_000)
    login(page, server.base_url)
    page.goto(f"{server.base_url}/patients/{pid}")
    patient_tab(page, "assessments")
    page.get_by_text("No FMA-UE yet.").wait_for()  # and no empty table
    assert page.get_by_test_id("assessments-table").count() == 0
    page.get_by_test_id("new-arat").focus()
    page.keyboard.press("Enter")
    page.get_by_test_id("assessment-assessor").focus()
    page.keyboard.type("KB")
    total = page.get_by_test_id("assessment-total")
    for key in (
        "grasp.block_10cm",
        "grip.pour_water",
        "pinch.ball_bearing_ring_finger",
        "gross.hand_behind_head",
    ):
        page.get_by_test_id(f"item-{key}").focus()
        page.keyboard.press("3")  # typing a digit picks that option in a <select>
    assert total.inner_text() == "12"
    page.get_by_test_id("arat-shortcut").focus()
    page.keyboard.press("Enter")
    assert total.inner_text() == "57"
    page.get_by_test_id("assessment-save").focus()
    page.keyboard.press("Enter")
    page.get_by_test_id("assessments-table").get_by_text("57 / 57").wait_for()
    rows = c.get(f"/api/patients/{pid}/assessments").json()
    assert rows["count"] == 1 and rows["data"][0]["total"] == 57
    assert len(rows["data"][0]["items"]) == 19  # the shortcut filled them in the browser


def test_audit_trail_shows_each_change_within_the_page_in_utc(server: Server, browser: Any) -> None:
    # a patient's create event carries ~20 fields: they wrap in their column, the page
    # does not grow sideways (it was 4500 px wide at 1400 px), and hostile text stays text;
    # times are UTC whatever the browser's zone (Tokyo here), and so are the filters
    c = server.client()
    body = {"code": "AUDIT-1", "affected_side": "right", "notes": HOSTILE}
    r = c.post("/api/patients", json=body)
    assert r.status_code == 201, r.text
    events = c.get("/api/audit", params={"object_type": "patient", "action": "create"}).json()
    at = next(e["at"] for e in events["data"] if e["new"].get("code") == "AUDIT-1")
    page = browser.new_page()
    cdp = browser.new_cdp_session(page)
    cdp.send("Emulation.setTimezoneOverride", {"timezoneId": "Asia/Tokyo"})
    assert page.evaluate("() => new Date(0).getTimezoneOffset()") == -540
    page.set_default_timeout(60_000)
    login(page, server.base_url)
    page.goto(f"{server.base_url}/audit")
    page.get_by_test_id("audit-object-type").fill("patient")
    table = page.get_by_test_id("audit-table")
    row = table.locator("tr", has_text="AUDIT-1").first
    row.wait_for()
    width = page.evaluate("() => [document.documentElement.scrollWidth, window.innerWidth]")
    assert width[0] <= width[1], width
    assert "affected_side right" in row.inner_text()  # one "key value" item per field
    assert row.locator("img, script").count() == 0
    assert page.evaluate("() => window.__pwned") is None
    when = datetime.fromisoformat(at.replace("Z", "+00:00")).astimezone(UTC)
    assert f"{when:%Y-%m-%d %H:%M:%S} UTC" in row.inner_text()
    # a bound one minute after the event, read as UTC, leaves it out
    page.get_by_test_id("audit-since").fill(f"{when + timedelta(minutes=1):%Y-%m-%dT%H:%M}")
    table.locator("tr", has_text="AUDIT-1").first.wait_for(state="detached")
    page.get_by_test_id("audit-since").fill(f"{when - timedelta(minutes=1):%Y-%m-%dT%H:%M}")
    table.locator("tr", has_text="AUDIT-1").first.wait_for()
