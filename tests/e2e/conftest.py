"""What the browser tests share: Debian's Chromium (never `playwright install`), a
browser for each test module, logging in and creating a patient through the dashboard."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from backend.launch import ROOT
from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD, require

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
]


@contextmanager
def chromium(**options: Any) -> Iterator[Any]:
    """A headless Chromium context on a fresh profile; ``options`` go to Playwright."""
    require("chromium", os.path.exists(CHROMIUM), f"{CHROMIUM} is not installed")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
        ctx = pw.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS, **options
        )
        try:
            yield ctx
        finally:
            ctx.close()


def require_dashboard() -> None:
    """Chromium and the built dashboard (checked before a test does any work)."""
    require("chromium", os.path.exists(CHROMIUM), f"{CHROMIUM} is not installed")
    require(
        "dashboard",
        (ROOT / "backend/static/index.html").exists(),
        "the dashboard is not built (make ui)",
    )


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """One Chromium per test module, for pages of the dashboard."""
    require_dashboard()
    with chromium(viewport={"width": 1400, "height": 1000}) as ctx:
        yield ctx


def login(page: Any, base_url: str) -> None:
    """Log in as the test admin (a no-op when the module's profile already is)."""
    page.goto(base_url + "/")
    page.wait_for_selector("[data-testid=login-email], [data-testid=user-email]")
    if page.get_by_test_id("user-email").count():
        return
    page.get_by_test_id("login-email").fill(ADMIN_EMAIL)
    page.get_by_test_id("login-password").fill(ADMIN_PASSWORD)
    page.get_by_test_id("login-submit").click()
    page.get_by_test_id("user-email").wait_for()


def create_patient(page: Any, code: str, side: str = "right") -> None:
    """Create a patient with the dashboard's form, wait for their page and open its
    "Start a session" tab."""
    page.get_by_test_id("patient-code").fill(code)
    page.get_by_test_id("patient-side").select_option(side)
    page.get_by_test_id("patient-create").click()
    page.get_by_test_id("patient-code-heading").wait_for()
    patient_tab(page, "start")


def patient_tab(page: Any, tab: str) -> None:
    """Select tab ``tab`` of the patient page (progress, sessions, assessments, exports,
    start) and wait for its panel."""
    page.get_by_test_id(f"patient-tab-{tab}").click()
    page.get_by_test_id(f"patient-panel-{tab}").wait_for()


def start_live_session(
    browser: Any, base_url: str, code: str, protocol: dict[str, str], kind: str | None = None
) -> Any:
    """A new page: log in, create patient ``code``, start a live session of ``kind`` (the
    form's default when None) from the station's defaults (not a clinical preset) with
    the ``protocol`` fields set, and wait until it runs.

    Field values go in as typed into the form (``select_option`` for a choice list)."""
    page = browser.new_page()
    page.set_default_timeout(60_000)
    login(page, base_url)
    create_patient(page, code)
    if kind is not None:
        page.get_by_test_id("session-kind").select_option(kind)
    page.get_by_test_id("session-pacing").select_option("live")
    page.get_by_test_id("session-preset").select_option("__defaults__")  # not a preset
    open_folds(page)
    for name, value in protocol.items():
        field = page.get_by_test_id(f"protocol-{name}")
        if field.evaluate("e => e.tagName") == "SELECT":
            field.select_option(value)
        else:
            field.fill(value)
    page.get_by_test_id("session-start").click()
    page.wait_for_function(
        "() => document.querySelector('[data-testid=session-status]')?.textContent === 'running'"
    )
    return page


def open_folds(page: Any) -> None:
    """Unfold the start form's folded parameters (controller, virtual patient)."""
    page.get_by_test_id("session-start").wait_for()
    page.evaluate("() => document.querySelectorAll('details.fold').forEach(d => { d.open = true })")


def not_blank(png: bytes, min_colours: int = 16) -> bool:
    """A screenshot that shows something: its decoded pixels have many colours and vary
    (a blank page, whatever its PNG bytes, has one or two)."""
    import io

    from PIL import Image, ImageStat

    image = Image.open(io.BytesIO(png)).convert("RGB")
    colours = image.getcolors(maxcolors=1 << 20) or []
    spread = max(ImageStat.Stat(image).stddev)
    return len(colours) >= min_colours and spread > 2.0


AXE = ROOT / "frontend/node_modules/axe-core/axe.min.js"


def axe_violations(page: Any) -> list[dict[str, Any]]:
    """axe-core's serious and critical violations on the page (iframes such as the
    viser view excluded)."""
    require("axe-core", AXE.exists(), "frontend/node_modules/axe-core is not installed")
    if not page.evaluate("() => typeof window.axe !== 'undefined'"):
        page.add_script_tag(path=str(AXE))
    found: list[dict[str, Any]] = page.evaluate(
        """async () => {
            const r = await window.axe.run(
              { exclude: [['iframe']] }, { resultTypes: ['violations'] });
            return r.violations
              .filter(v => v.impact === 'serious' || v.impact === 'critical')
              .map(v => ({
                id: v.id,
                impact: v.impact,
                nodes: v.nodes.map(n => n.target.join(' ')).slice(0, 5),
              }));
        }"""
    )
    return found
