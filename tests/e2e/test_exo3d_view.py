"""The patient's 3-D task view of exo3d_fes in a real Chromium (paper 003, Fig. 16): the
reference sphere, the hand coloured by its error, the start-pose ghost and the score
shown after a trial, inside the dashboard's viewer iframe."""

from __future__ import annotations

import io
import re
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import start_live_session

pytestmark = pytest.mark.e2e


def _colour_pixels(png: bytes) -> dict[str, int]:
    import numpy as np
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)
    # the 3-D canvas: viser's panel is collapsed to a strip on the right
    rgb = rgb[:, : int(0.92 * rgb.shape[1])]
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    sphere = (b > 170) & (r < 150) & (b - r > 70) & (b - g > 30)  # blue reference sphere
    # the hand's green-to-red error colour (the arm is skin-coloured, the exo grey)
    hand = (b < 110) & (np.abs(r - g) > 50) & (np.maximum(r, g) > 120) & (np.minimum(r, g) < 200)
    return {"sphere": int(sphere.sum()), "hand": int(hand.sum())}


def test_live_exo3d_view_shows_sphere_coloured_hand_and_score(
    server: Server,
    browser: Any,
    tmp_path: Path,
) -> None:
    protocol = {"trials": "3", "movement_s": "3", "padding_s": "0.5", "rest_s": "20"}
    page = start_live_session(browser, server.base_url, "E2E-3D", protocol)
    frame = page.frame_locator("[data-testid=viewer-frame]")
    frame.locator("canvas").first.wait_for(state="visible", timeout=90_000)
    page.wait_for_timeout(3000)  # the arm is moving towards the sphere
    shot = page.get_by_test_id("viewer-frame").screenshot(
        timeout=90_000, path=str(tmp_path / "exo3d_view.png")
    )
    counts = _colour_pixels(shot)
    assert counts["sphere"] >= 10, counts  # partly hidden by the hand when on target
    assert counts["hand"] > 100, counts
    # the stimulated joints' errors plot live, one chart each
    for joint in ("b", "e"):
        page.wait_for_function(
            f"() => Number(document.querySelector('[data-testid=live-exo3d-error-{joint}]')"
            "?.getAttribute('data-points')) > 10"
        )
    # after the first trial (4 s) the score is shown (scene label and side panel): the
    # panel is collapsed by the dashboard, and opened here by hand as a therapist would
    page.wait_for_selector("[data-testid=viewer-frame][data-panel-watch=done]", timeout=60_000)
    frame.locator('[aria-label="Expand column"]').first.click()
    score = frame.get_by_text(re.compile(r"Score \d+ %")).first
    score.wait_for(state="attached", timeout=90_000)
    assert 0 <= int(re.findall(r"\d+", score.text_content() or "")[0]) <= 100
    page.get_by_test_id("control-stop").click()
