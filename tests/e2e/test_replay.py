"""A trial replay file, downloaded, plays offline in a real Chromium (WebGL via SwiftShader)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from tests.conftest import require
from tests.e2e.test_dashboard import CHROMIUM, CHROMIUM_FLAGS

pytestmark = pytest.mark.e2e


def _replay_html() -> str:
    from backend.patients.models import Patient
    from backend.reports import replay
    from backend.sessions.models import RehabSession, Trial
    from sim import samples as codec
    from sim.patient import ArmAnthropometrics
    from sim.protocol import Exo3dFesProtocol
    from sim.stations.exo3d_fes import Exo3dFesStation, run_trial

    protocol = Exo3dFesProtocol(trials=1, movement_s=4.0, padding_s=0.5)
    station = Exo3dFesStation(protocol, ArmAnthropometrics(), 0)
    result, _ = run_trial(station, 0)
    data = replay.build_recording(
        session=RehabSession(kind="exo3d_fes", protocol=protocol.model_dump(mode="json")),
        patient=Patient(upper_arm_length_m=0.30, forearm_length_m=0.27),
        trial=Trial(index=0, samples=codec.encode(result.samples)),
    )
    return replay.standalone_html(data, title="Replay test")


def test_downloaded_replay_plays_offline_with_a_scrub_bar(tmp_path: Path) -> None:
    require("chromium", os.path.exists(CHROMIUM), f"{CHROMIUM} is not installed")
    from playwright.sync_api import sync_playwright

    page_file = tmp_path / "replay.html"
    page_file.write_text(_replay_html())
    with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
        ctx = pw.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_FLAGS,
            viewport={"width": 1000, "height": 700},
            offline=True,  # the file must play with no network at all
        )
        try:
            page = ctx.new_page()
            page.set_default_timeout(90_000)
            page.goto(page_file.as_uri())
            canvas = page.locator("canvas").first
            canvas.wait_for(state="visible")
            # viser's playback bar: a range input (the scrub bar) whose value advances
            scrub = page.locator("input[type=range], [role=slider]").first
            scrub.wait_for(state="attached")
            page.wait_for_timeout(2500)
            shot = page.screenshot(timeout=90_000, path=str(tmp_path / "replay.png"))
            assert len(set(shot[::97])) > 20  # the arm is drawn, not a blank page
        finally:
            ctx.close()
