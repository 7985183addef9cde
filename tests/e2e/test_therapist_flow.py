"""Issue 19's "Done when", as a therapist in Chromium with the clinical fields only: log
in, create a patient, start a preset session, open the patient display from its token
in a second browser (no login), E-STOP (its keyboard shortcut), reset, resume, finish,
see the summary, open a trial and the PDF report. A screenshot of every step at
1400x900 goes to the test's tmp dir; axe-core finds no serious or critical violation
on any page."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import (
    CHROMIUM,
    CHROMIUM_FLAGS,
    axe_violations,
    create_patient,
    login,
    not_blank,
    patient_tab,
    require_dashboard,
)

pytestmark = pytest.mark.e2e

SIZE: Any = {"width": 1400, "height": 900}  # Playwright's ViewportSize


@pytest.fixture(scope="module")
def two_browsers() -> Any:
    """Two Chromium contexts apart (own cookies): the therapist's and the patient's."""
    require_dashboard()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chrome = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS)
        try:
            yield chrome.new_context(viewport=SIZE), chrome.new_context(viewport=SIZE)
        finally:
            chrome.close()


def _status(page: Any, status: str, timeout: float = 60_000) -> None:
    page.wait_for_function(
        "s => document.querySelector('[data-testid=session-status]')?.textContent === s",
        arg=status,
        timeout=timeout,
    )


def _step(
    page: Any, tmp_path: Path, name: str, checked: dict[str, list[Any]], at: str = ""
) -> None:
    """Screenshot the page (decoded, not blank; scrolled to test id ``at`` or the top)
    and run axe-core on it."""
    if at:
        page.get_by_test_id(at).scroll_into_view_if_needed()
    else:
        page.evaluate("() => window.scrollTo(0, 0)")
    shot = page.screenshot(path=str(tmp_path / f"{len(checked) + 1:02d}_{name}.png"))
    assert not_blank(shot, min_colours=8), name
    checked[name] = axe_violations(page)


def test_therapist_runs_a_preset_session_end_to_end(
    server: Server, two_browsers: Any, tmp_path: Path
) -> None:
    therapist, patient = two_browsers
    checked: dict[str, list[Any]] = {}
    page = therapist.new_page()
    page.set_viewport_size(SIZE)
    page.set_default_timeout(60_000)

    # 1. log in (the login page itself is checked first)
    page.goto(server.base_url + "/login")
    page.wait_for_selector("[data-testid=login-email], [data-testid=user-email]")
    if page.get_by_test_id("login-email").count():
        _step(page, tmp_path, "login", checked)
    login(page, server.base_url)
    _step(page, tmp_path, "patients", checked)

    # 2. create a patient
    create_patient(page, "E2E-019")
    page.get_by_test_id("session-start").wait_for()
    _step(page, tmp_path, "patient", checked)

    # planar_fes's task list is a list editor (one row per task), not a JSON text box
    page.get_by_test_id("session-kind").select_option("planar_fes")
    page.get_by_test_id("session-preset").select_option("lines_slow_20_40")
    tasks = page.get_by_test_id("protocol-tasks-item")
    assert tasks.count() == 2
    page.get_by_test_id("protocol-tasks-add").click()
    assert tasks.count() == 3
    page.get_by_role("button", name="Remove task 3").click()
    assert tasks.count() == 2
    assert page.locator("#protocol-tasks-1-angle_deg").input_value() == "40"

    # 3. a preset of the planar_hybrid station; only clinical fields are in view
    page.get_by_test_id("session-kind").select_option("planar_hybrid")
    preset = page.get_by_test_id("session-preset")
    preset.select_option("oblique_active_resist")
    assert page.get_by_test_id("protocol-trajectory").input_value() == "left_oblique"
    assert page.get_by_test_id("protocol-load_kind").input_value() == "resist"
    # research and simulation parameters are folded away
    assert not page.get_by_test_id("protocol-controller").is_visible()
    assert not page.get_by_test_id("protocol-max_force_n").is_visible()
    assert page.get_by_test_id("research-fields").get_attribute("open") is None
    page.get_by_test_id("session-pacing").select_option("live")
    page.get_by_test_id("protocol-trials").fill("3")  # clinical fields: a short session
    page.get_by_test_id("protocol-rest_s").fill("6")  # rests long enough to see the countdown
    assert page.get_by_test_id("session-preset").input_value() == "__custom__"
    _step(page, tmp_path, "start_form", checked, at="session-start")
    page.get_by_test_id("session-start").click()
    _status(page, "running")
    page.get_by_test_id("estop").wait_for()
    assert "Esc" in page.get_by_test_id("estop-help").inner_text()  # the shortcut, on the page
    _step(page, tmp_path, "session_running", checked)
    session_url = page.url
    session_id = int(session_url.rstrip("/").rsplit("/", 1)[1])

    # 4. the patient display, from its token, in a browser that never logged in; the
    # therapist holds the session (pause) while the patient's screen is set up
    page.get_by_test_id("control-pause").click()
    _status(page, "paused")
    page.get_by_test_id("display-token").click()
    link = page.get_by_test_id("display-link")
    link.wait_for()
    display_url = server.base_url + (link.get_attribute("href") or "")
    assert f"/display/{session_id}?token=" in display_url
    screen = patient.new_page()
    screen.set_default_timeout(60_000)
    screen.goto(display_url)
    screen.get_by_test_id("display-page").wait_for()
    assert screen.get_by_test_id("login-email").count() == 0
    assert screen.get_by_test_id("estop").count() == 0  # no controls
    assert screen.locator("button").count() == 0
    screen.wait_for_function(
        "() => /Movement \\d+ of 3/.test("
        "document.querySelector('[data-testid=display-trial]')?.textContent ?? '')"
    )
    # the 3-D view through the token's own proxy: viser connects and draws
    view = screen.frame_locator("[data-testid=display-frame]")
    view.locator("canvas").first.wait_for(state="visible", timeout=90_000)
    # viser's developer panel (scene tree, dev settings, the socket URL) is collapsed
    screen.wait_for_selector("[data-testid=display-frame][data-panel=collapsed]")
    view.get_by_text("Dev Settings").first.wait_for(state="hidden", timeout=10_000)
    _step(screen, tmp_path, "patient_display", checked)
    page.get_by_test_id("control-resume").click()
    _status(page, "running")
    # between trials: a large countdown to the next movement
    countdown = screen.get_by_test_id("display-countdown")
    countdown.wait_for(timeout=90_000)
    assert 0 < int(countdown.locator("strong").inner_text()) <= 6
    screen.screenshot(path=str(tmp_path / "05b_patient_display_countdown.png"))

    # 5. E-STOP with its keyboard shortcut, reset, resume
    page.keyboard.press("Escape")
    _status(page, "estopped")
    _step(page, tmp_path, "estopped", checked)
    page.get_by_test_id("control-reset").click()
    _status(page, "paused")
    page.get_by_test_id("control-resume").click()
    _status(page, "running")
    # a wrong token opens nothing
    screen.goto(f"{server.base_url}/display/{session_id}?token=1.bad")
    screen.get_by_test_id("display-error").wait_for()

    # 6. finish
    _status(page, "completed", timeout=180_000)

    # 7. the summary, and no empty live panel or floating E-STOP
    page.get_by_test_id("session-summary").wait_for()
    assert page.get_by_test_id("live-idle").count() == 0
    assert page.get_by_test_id("viewer-placeholder").count() == 0
    assert page.get_by_test_id("estop").count() == 0
    assert page.get_by_test_id("control-pause").count() == 0
    page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=summary-error-chart]')"
        "?.getAttribute('data-points')) === 3"
    )
    assert int(page.get_by_test_id("summary-safety").inner_text()) >= 1  # the e-stop
    # the session's times carry their zone
    assert (
        "UTC" in page.locator(".session-meta").inner_text()
        or "GMT" in page.locator(".session-meta").inner_text()
    )
    _step(page, tmp_path, "summary", checked)

    # 8. a trial: reference vs actual leads, raw channels folded, no horizontal scroll
    page.get_by_test_id("trial-row").first.get_by_role("link").click()
    page.get_by_test_id("trial-lead").wait_for()
    lead = page.get_by_test_id("trial-lead").locator("[data-testid^=lead-]")
    lead.first.wait_for()
    page.wait_for_function(
        "() => [...document.querySelectorAll('[data-testid^=lead-]')]"
        ".every(c => Number(c.getAttribute('data-y-ticks')) >= 3"
        " && Number(c.getAttribute('data-x-ticks')) >= 3)"
    )
    assert page.get_by_test_id("all-channels").get_attribute("open") is None
    # the metrics (identification errors included) fold away below the lead charts
    fold = page.get_by_test_id("trial-metrics-fold")
    assert fold.get_attribute("open") is None
    assert page.evaluate(
        "() => Boolean(document.querySelector('[data-testid=trial-lead]')"
        ".compareDocumentPosition(document.querySelector('[data-testid=trial-metrics-fold]'))"
        " & Node.DOCUMENT_POSITION_FOLLOWING)"
    )
    scroll = page.evaluate(
        "() => document.documentElement.scrollWidth - document.documentElement.clientWidth"
    )
    assert scroll <= 0, f"horizontal scroll of {scroll} px"
    _step(page, tmp_path, "trial", checked)

    # the PDF report of the patient
    page.goto(session_url)
    page.get_by_test_id("session-summary").wait_for()
    page.get_by_role("link", name="← Patient").click()
    # the patient page opens at progress at a glance, with the adherence
    page.wait_for_function(
        "() => (document.querySelector('[data-testid=adherence]')?.textContent ?? '')"
        ".includes('1 of 1 finished sessions completed')"
    )
    # the start form remembers this patient's last protocol
    patient_tab(page, "start")
    page.get_by_test_id("session-preset").wait_for()
    assert page.get_by_test_id("session-kind").input_value() == "planar_hybrid"
    assert page.get_by_test_id("session-preset").input_value() == "__last__"
    assert page.get_by_test_id("protocol-trials").input_value() == "3"
    assert page.get_by_test_id("protocol-rest_s").input_value() == "6"
    patient_tab(page, "exports")
    pdf_href = page.get_by_test_id("report-pdf").get_attribute("href")
    assert pdf_href
    answer = page.request.get(server.base_url + pdf_href)
    assert answer.ok and answer.body()[:5] == b"%PDF-"
    (tmp_path / "report.pdf").write_bytes(answer.body())

    bad = {name: v for name, v in checked.items() if v}
    assert not bad, bad
    assert len(checked) >= 9
