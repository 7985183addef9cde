"""Clinical records in a real Chromium: hostile text is shown verbatim and stays inert;
an ARAT is entered by keyboard alone with the shortcut and the total updating."""

from __future__ import annotations

from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import login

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
