"""The four plots of paper 001's Fig. 12 for a planar_hybrid session in a real Chromium:
path over the planned path, speed, tangential force and |normal force|, live while the
trial runs and again on the stored trial's page."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import start_live_session

pytestmark = pytest.mark.e2e

PLOTS = ("path", "speed", "force-t", "force-n")


def _points(page: Any, prefix: str) -> dict[str, int]:
    return {
        name: int(page.get_by_test_id(f"{prefix}-{name}").get_attribute("data-points") or 0)
        for name in PLOTS
    }


def test_fig12_plots_live_and_on_the_trial_page(
    server: Server,
    browser: Any,
    tmp_path: Path,
) -> None:
    # one slow circle (~18 s at 5 cm/s): the live panel gives way to the summary when
    # the session is over, so the session outlasts the live checks
    protocol = {
        "trials": "1",
        "trajectory": "circle",
        "mode": "active",
        "load_n": "10",
        "speed_m_s": "0.05",
    }
    page = start_live_session(browser, server.base_url, "E2E-FIG12", protocol, "planar_hybrid")

    # live: all four plots fill as the frames arrive
    page.get_by_test_id("live-fig12").wait_for()
    page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=live-force-t]')"
        "?.getAttribute('data-points')) > 10"
    )
    before = _points(page, "live")
    page.wait_for_timeout(1500)
    after = _points(page, "live")
    assert all(after[k] > before[k] > 0 for k in PLOTS), (before, after)
    # labels known only once the session runs (the error unit, the set load) reach the
    # charts, which were drawn before the first frame
    for chart, text in (("error-chart", "error (cm)"), ("live-force-t", "set -10.0 N")):
        page.wait_for_function(
            "([id, text]) => (document.querySelector(`[data-testid=${id}] .u-legend`)"
            "?.textContent ?? '').includes(text)",
            arg=[chart, text],
            timeout=10_000,
        )
    page.get_by_test_id("live-fig12").screenshot(path=str(tmp_path / "fig12_live.png"))

    # the circle finishes; its stored trial shows the same four plots
    page.wait_for_function(
        "() => document.querySelector('[data-testid=session-status]')?.textContent === 'completed'",
        timeout=120_000,
    )
    session_url = page.url
    # opened again when it is over, the session page shows its summary, no live panel
    page.reload()
    page.get_by_test_id("session-summary").wait_for()
    assert page.get_by_test_id("live-idle").count() == 0
    assert page.get_by_test_id("error-chart").count() == 0
    assert page.get_by_test_id("live-fig12").count() == 0
    assert int(page.get_by_test_id("summary-error-chart").get_attribute("data-points") or 0) == 1
    # the trials table: declared labels with units in the headers, each trial's kind
    head = page.get_by_test_id("trial-table").locator("thead").inner_text()
    assert "RMS error (cm)" in head and "Mean path error, cm" in head and "_" not in head
    assert page.get_by_test_id("trial-kind").all_inner_texts() == ["resisted"]
    page.goto(session_url.rstrip("/") + "/trials/0")
    page.get_by_test_id("trial-fig12").wait_for()
    page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=trial-force-n]')"
        "?.getAttribute('data-points')) > 100"
    )
    stored = _points(page, "trial")
    assert all(n > 100 for n in stored.values()), stored
    # the path plot draws the planned circle and the end point's trace (two lines)
    lines = page.get_by_test_id("trial-path").locator("polyline")
    assert lines.count() == 2
    for k in range(2):
        assert len((lines.nth(k).get_attribute("points") or "").split()) > 100
    # a set load of 10 N against the movement is named on the tangential force plot
    assert "-10.0 N" in page.get_by_test_id("trial-fig12").inner_text()
    page.get_by_test_id("trial-fig12").screenshot(path=str(tmp_path / "fig12_trial.png"))
