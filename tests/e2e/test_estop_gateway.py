"""The dashboard's e-stop goes to the control gateway, and to the API's route when the
gateway cannot be reached: in a real Chromium, against `rehab api` + its gateway."""

from __future__ import annotations

from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import start_live_session

pytestmark = pytest.mark.e2e

STATUS = "() => document.querySelector('[data-testid=session-status]')?.textContent === '{}'"


def _control_posts(page: Any) -> list[str]:
    posts: list[str] = []
    page.on(
        "request",
        lambda r: posts.append(r.url) if r.method == "POST" and "/control" in r.url else None,
    )
    return posts


def test_estop_through_the_gateway_then_the_api_when_it_is_unreachable(
    server: Server, browser: Any
) -> None:
    assert server.control_url is not None
    page = start_live_session(browser, server.base_url, "E2E-GW", {"trials": "4"})
    posts = _control_posts(page)
    sid = page.url.rstrip("/").rsplit("/", 1)[-1]

    # 1. the gateway answers: the e-stop went there (cross-origin, cookie + CSRF header)
    page.get_by_test_id("estop").click()
    page.wait_for_function(STATUS.format("estopped"))
    page.get_by_test_id("estop-ok").wait_for()
    assert posts == [f"{server.control_url}/api/sessions/{sid}/control"]
    assert page.get_by_test_id("estop-ok").inner_text() != ""

    page.get_by_test_id("control-reset").click()
    page.wait_for_function(STATUS.format("paused"))
    page.get_by_test_id("control-resume").click()
    page.wait_for_function(STATUS.format("running"))

    # 2. the gateway unreachable (the request fails in the browser): the API's route
    page.route(f"{server.control_url}/**", lambda route: route.abort())
    posts.clear()
    page.keyboard.press("Escape")  # the e-stop's key
    page.wait_for_function(STATUS.format("estopped"))
    assert posts == [
        f"{server.control_url}/api/sessions/{sid}/control",
        f"{server.base_url}/api/sessions/{sid}/control",
    ]
    page.get_by_test_id("control-stop").click()
    page.wait_for_function(STATUS.format("stopped"))
