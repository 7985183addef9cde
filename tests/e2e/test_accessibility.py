"""axe-core on every page of the dashboard that the therapist's end-to-end flow does not
already check (tests/e2e/test_therapist_flow.py covers login, patients, patient, start
form, running session, patient display, e-stopped session, summary and trial): users and
sites, audit trail, an assessment with its correction form open, the studies page,
the not-found page, the patient display's error screen and the patient page's
assessments with a new ARAT form open. No serious or critical violation on any (the viser
iframe aside)."""

from __future__ import annotations

from typing import Any

import pytest

from tests.backend.clinic import arat_items
from tests.conftest import Server
from tests.e2e.conftest import axe_violations, login

pytestmark = pytest.mark.e2e


def test_every_other_page_has_no_serious_axe_violation(server: Server, browser: Any) -> None:
    c = server.client()
    r = c.post("/api/patients", json={"code": "AXE-1", "affected_side": "left"})
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    body = {
        "instrument": "arat",
        "assessed_on": "2026-02-01",
        "assessor": "AB",
        "phase": "baseline",
        "arm": "left",
        "items": arat_items(2),
    }
    r = c.post(f"/api/patients/{pid}/assessments", json=body)
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    correction = {k: v for k, v in body.items() if k != "instrument"}
    correction.update(items=arat_items(3), reason="typo")
    r = c.put(f"/api/assessments/{aid}", json=correction)
    assert r.status_code == 200, r.text

    page = browser.new_page()
    page.set_default_timeout(60_000)
    login(page, server.base_url)
    checked: dict[str, list[Any]] = {}

    page.goto(f"{server.base_url}/admin")
    page.get_by_test_id("sites-table").locator("tbody tr").first.wait_for()
    page.get_by_test_id("users-table").locator("tbody tr").first.wait_for()
    checked["admin"] = axe_violations(page)

    page.goto(f"{server.base_url}/audit")
    page.get_by_test_id("audit-table").locator("tbody tr").first.wait_for()
    checked["audit"] = axe_violations(page)

    page.goto(f"{server.base_url}/assessments/{aid}")
    page.get_by_test_id("assessment-versions").locator("li").nth(1).wait_for()
    checked["assessment"] = axe_violations(page)
    page.get_by_test_id("assessment-correct").click()
    page.get_by_test_id("assessment-save").wait_for()
    checked["assessment_correction"] = axe_violations(page)

    page.goto(f"{server.base_url}/studies")
    page.locator("main h1").first.wait_for()
    checked["studies"] = axe_violations(page)

    page.goto(f"{server.base_url}/no-such-page")
    page.get_by_test_id("not-found").wait_for()
    checked["not_found"] = axe_violations(page)

    # the patient display's error screen (a wrong token), outside the logged-in shell
    page.goto(f"{server.base_url}/display/1?token=1.bad")
    page.get_by_test_id("display-error").wait_for()
    checked["display_error"] = axe_violations(page)

    # the patient page with an assessment on record and the new-ARAT form open
    page.goto(f"{server.base_url}/patients/{pid}?tab=assessments")
    page.get_by_test_id("assessments-table").first.wait_for()
    page.get_by_test_id("new-arat").click()
    page.get_by_test_id("assessment-save").wait_for()
    checked["patient_assessments"] = axe_violations(page)

    bad = {name: v for name, v in checked.items() if v}
    assert not bad, bad
