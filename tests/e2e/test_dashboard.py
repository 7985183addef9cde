"""The dashboard in a real Chromium: log in, create a patient, start a live session,
see the 3-D view render and the error chart move, press E-STOP, see `estopped`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import create_patient, login, not_blank, open_folds

pytestmark = pytest.mark.e2e


def test_live_session_view_chart_and_estop(server: Server, browser: Any, tmp_path: Path) -> None:
    page = browser.new_page()
    page.set_default_timeout(60_000)
    login(page, server.base_url)
    create_patient(page, "E2E-001")
    assert "E2E-001" in page.get_by_test_id("patient-code-heading").inner_text()

    page.get_by_test_id("session-pacing").select_option("live")
    page.get_by_test_id("session-preset").select_option("__defaults__")
    open_folds(page)
    page.get_by_test_id("protocol-trials").fill("3")
    page.get_by_test_id("protocol-movement_s").fill("20")
    page.get_by_test_id("session-start").click()

    status = page.get_by_test_id("session-status")
    page.wait_for_function(
        "() => document.querySelector('[data-testid=session-status]')?.textContent === 'running'"
    )
    # the 3-D view: viser's page inside the same-origin iframe draws into a WebGL canvas
    frame = page.frame_locator("[data-testid=viewer-frame]")
    canvas = frame.locator("canvas").first
    canvas.wait_for(state="visible", timeout=90_000)
    box = canvas.bounding_box()
    assert box is not None and box["width"] > 100 and box["height"] > 100
    shot = page.get_by_test_id("viewer-frame").screenshot(
        timeout=90_000, path=str(tmp_path / "viewer.png")
    )
    assert not_blank(shot)  # decoded pixels, not the compressed bytes

    # the live error chart moves
    chart = page.get_by_test_id("error-chart")
    page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=error-chart]')"
        "?.getAttribute('data-points')) > 5"
    )
    before = int(chart.get_attribute("data-points") or 0)
    page.wait_for_timeout(1500)
    after = int(chart.get_attribute("data-points") or 0)
    assert after > before

    page.get_by_test_id("estop").click()
    page.wait_for_function(
        "() => document.querySelector('[data-testid=session-status]')?.textContent === 'estopped'"
    )
    assert status.inner_text() == "estopped"
    page.screenshot(path=str(tmp_path / "session.png"))
    page.get_by_test_id("control-stop").click()
    page.wait_for_function(
        "() => document.querySelector('[data-testid=session-status]')?.textContent === 'stopped'"
    )
