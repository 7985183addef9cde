"""Issue 16's Studies page in Chromium, as a researcher: define a small study (2 arms x 2
patients x 1 session, short protocols) from the protocol forms, watch it complete, and read
the CI bands of its outcome chart and the differences between its arms. The rendered
values are those of ``GET /api/studies/{id}/results``; axe-core finds no serious or
critical violation on the page."""

from __future__ import annotations

from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import axe_violations

pytestmark = pytest.mark.e2e

RESEARCHER = ("researcher.e2e@example.org", "long-password-16")
#: one assisted trial of a 2 s movement, nothing around it
SHORT = {"trials": "1", "movement_s": "2", "padding_s": "0", "rest_s": "0"}


def _researcher(server: Server) -> None:
    admin = server.client()
    try:
        site = admin.post("/api/sites", json={"code": "S16", "name": "Study site"})
        assert site.status_code == 201, site.text
        r = admin.post(
            "/api/users",
            json={
                "email": RESEARCHER[0],
                "password": RESEARCHER[1],
                "role": "researcher",
                "site_id": site.json()["id"],
            },
        )
        assert r.status_code == 201, r.text
    finally:
        admin.close()


def _fmt(x: float | None, digits: int = 3) -> str:
    """The page's number format (``fmt`` in StudiesPage.tsx: toPrecision, then Number)."""
    if x is None:
        return "\u2013"  # an en dash
    text = f"{float(f'{x:.{digits}g}'):.15g}"
    return text if "e" not in text else str(float(text))


def _fill_arm(page: Any, i: int, name: str, fields: dict[str, str]) -> None:
    page.get_by_test_id(f"study-arm-{i}-name").fill(name)
    page.get_by_test_id(f"study-arm-{i}-edit").click()
    form = page.get_by_test_id("study-arm-protocol")
    form.wait_for()
    page.evaluate("() => document.querySelectorAll('details.fold').forEach(d => { d.open = true })")
    for field, value in fields.items():
        box = page.get_by_test_id(f"protocol-{field}")
        kind = box.evaluate("e => e.tagName + ':' + (e.type || '')")
        if kind.startswith("SELECT"):
            box.select_option(value)
        elif kind == "INPUT:checkbox":
            box.set_checked(value == "true")
        else:
            box.fill(value)


def test_a_researcher_defines_a_study_on_the_page_and_reads_its_results(
    server: Server, browser: Any
) -> None:
    _researcher(server)
    page = browser.new_page()
    page.set_default_timeout(60_000)
    page.goto(server.base_url + "/login")
    page.get_by_test_id("login-email").fill(RESEARCHER[0])
    page.get_by_test_id("login-password").fill(RESEARCHER[1])
    page.get_by_test_id("login-submit").click()
    page.get_by_test_id("user-email").wait_for()
    page.get_by_test_id("nav-studies").click()
    page.get_by_test_id("study-form").wait_for()
    page.get_by_test_id("study-arm-1-edit").wait_for()  # the protocol catalogue is in

    page.get_by_test_id("study-name").fill("phase lead vs Newton (e2e)")
    page.get_by_test_id("study-seed").fill("16")
    page.get_by_test_id("study-patients").fill("4")
    page.get_by_test_id("study-sessions").fill("1")
    common = {**SHORT, "unassisted_tracking": "false"}
    _fill_arm(page, 0, "phase lead", {**common, "algorithm": "phase_lead"})
    _fill_arm(page, 1, "newton", {**common, "algorithm": "newton"})
    # each arm's summary says what its protocol form changed
    assert "algorithm = newton" in page.get_by_test_id("study-arm-1-summary").inner_text()
    assert "algorithm" not in page.get_by_test_id("study-arm-0-summary").inner_text()
    assert "trials = 1" in page.get_by_test_id("study-arm-0-summary").inner_text()
    page.get_by_test_id("study-outcome-unassisted_error").set_checked(False)
    page.get_by_test_id("study-outcome-fmaue").set_checked(True)
    page.get_by_test_id("study-outcome-hand_rms_error_m").set_checked(True)
    page.get_by_test_id("study-create").click()

    # watch it run to the end (the page polls the study)
    view = page.get_by_test_id("study-view")
    view.wait_for()
    page.wait_for_function(
        "() => document.querySelector('[data-testid=study-status]')?.textContent === '(completed)'",
        timeout=180_000,
    )
    assert page.get_by_test_id("study-progress").inner_text() == "4 / 4 sessions"

    # what the page was given: the study as stored, and its results
    api = server.client(*RESEARCHER)
    try:
        study = api.get("/api/studies").json()["items"][0]
        assert [a["name"] for a in study["arms"]] == ["phase lead", "newton"]
        assert [a["protocol"]["algorithm"] for a in study["arms"]] == ["phase_lead", "newton"]
        assert all(a["protocol"]["trials"] == 1 for a in study["arms"])
        assert sorted(p["arm"] for p in study["patients"]) == ["newton"] * 2 + ["phase lead"] * 2
        results = api.get(f"/api/studies/{study['id']}/results").json()
    finally:
        api.close()

    # the CI bands: a band per arm over baseline and session 1 on the FMA-UE chart
    page.get_by_test_id("study-chart-fmaue").wait_for()
    for arm in ("phase lead", "newton"):
        band = page.locator(f"[data-testid='ci-band-fmaue-{arm}'] polygon")
        assert band.count() == 1, arm
        assert len(band.get_attribute("points").split()) == 4  # 2 sessions x (high, low)
    summaries = [
        r for r in results["summaries"] if r["outcome"] == "fmaue" and r["ci_low"] is not None
    ]
    assert {(r["arm"], r["session"]) for r in summaries} == {
        (a, k) for a in ("phase lead", "newton") for k in (0, 1)
    }
    assert all(r["ci_low"] <= r["mean"] <= r["ci_high"] for r in summaries)

    # the differences between arms, as the results give them, with their CI and test
    forest = page.get_by_test_id("study-forest")
    forest.wait_for()
    rows = page.get_by_test_id("study-difference")
    shown = [c for c in results["comparisons"] if c["difference"] is not None]
    assert shown and rows.count() == len(shown)
    assert any(c["outcome"] == "fmaue" for c in shown)
    for k, c in enumerate(shown):
        cells = rows.nth(k).locator("td").all_inner_texts()
        assert cells[0] == c["outcome"]
        assert cells[2] == "newton \u2212 phase lead"  # a minus sign
        assert cells[3].split(" ")[0] == _fmt(c["difference"]), (cells, c)
        assert cells[4] == f"[{_fmt(c['ci_low'])}, {_fmt(c['ci_high'])}]", (cells, c)
        assert cells[5] == _fmt(c["p_value"], 2)
    assert shown[0]["test"] in forest.locator("figcaption").inner_text()

    violations = axe_violations(page)
    assert not violations, violations
