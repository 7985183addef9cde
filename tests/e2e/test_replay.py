"""A trial replay file, downloaded, plays offline in a real Chromium (WebGL via SwiftShader)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.conftest import Server, wait_for
from tests.e2e.conftest import chromium, login, not_blank, patient_tab, require_dashboard

pytestmark = pytest.mark.e2e


def _replay_html() -> str:
    from backend.patients.models import Patient
    from backend.reports import replay
    from backend.sessions.models import RehabSession, Trial
    from sim import samples as codec
    from sim.patient import ArmAnthropometrics
    from sim.protocol import Exo3dFesProtocol
    from sim.station import run_trial
    from sim.stations.exo3d_fes import Exo3dFesStation

    protocol = Exo3dFesProtocol(trials=1, movement_s=4.0, padding_s=0.5)
    station = Exo3dFesStation(protocol, ArmAnthropometrics(), 0)
    result, _ = run_trial(station, 0)
    data = replay.build_recording(
        session=RehabSession(kind="exo3d_fes", protocol=protocol.model_dump(mode="json")),
        patient=Patient(upper_arm_length_m=0.30, forearm_length_m=0.27),
        trial=Trial(index=0, samples=codec.encode(result.samples)),
    )
    return replay.standalone_html(data, title="Replay test")


def _completed_batch_session(c: Any, patient_id: int, kind: str, protocol: dict[str, Any]) -> int:
    """Start a batch session through the API and wait until the worker has completed it."""
    r = c.post(
        "/api/sessions",
        json={"patient_id": patient_id, "kind": kind, "pacing": "batch", "protocol": protocol},
    )
    assert r.status_code == 201, r.text
    sid = int(r.json()["id"])
    wait_for(
        lambda: c.get(f"/api/sessions/{sid}").json()["status"] in ("completed", "failed"),
        timeout=300,
        what=f"the {kind} session to finish",
    )
    assert c.get(f"/api/sessions/{sid}").json()["status"] == "completed"
    return sid


def _scrub_advances(scrub: Any, page: Any) -> tuple[float, float]:
    """The scrub bar's position before and once it has moved on (fails if it does not)."""
    read = "e => Number(e.value ?? e.getAttribute('aria-valuenow'))"
    first = float(scrub.evaluate(read))
    for _ in range(60):
        page.wait_for_timeout(250)
        now = float(scrub.evaluate(read))
        if now > first:
            return first, now
        first = min(first, now)  # a loop back to the start: measure from there
    raise AssertionError(f"the replay's scrub position stays at {first}")


def test_downloaded_replay_plays_offline_with_a_scrub_bar(tmp_path: Path) -> None:
    page_file = tmp_path / "replay.html"
    page_file.write_text(_replay_html())
    # the file must play with no network at all
    with chromium(viewport={"width": 1000, "height": 700}, offline=True) as ctx:
        page = ctx.new_page()
        page.set_default_timeout(90_000)
        page.goto(page_file.as_uri())
        canvas = page.locator("canvas").first
        canvas.wait_for(state="visible")
        # viser's playback bar: a range input (the scrub bar) whose value advances
        scrub = page.locator("input[type=range], [role=slider]").first
        scrub.wait_for(state="attached")
        before, after = _scrub_advances(scrub, page)
        assert after > before
        shot = page.screenshot(timeout=90_000, path=str(tmp_path / "replay.png"))
        assert not_blank(shot)  # the arm is drawn (decoded pixels), not a blank page


def test_trial_replay_plays_in_the_dashboard(server: Server, tmp_path: Path) -> None:
    """A batch trial run by the real worker plays back from the trial page's replay panel."""
    require_dashboard()
    c = server.client()
    pid = c.post("/api/patients", json={"code": "E2E-REPLAY", "affected_side": "right"})
    assert pid.status_code == 201, pid.text
    protocol = {"trials": 1, "movement_s": 3.0, "padding_s": 0.5}
    sid = _completed_batch_session(c, pid.json()["id"], "exo3d_fes", protocol)
    with chromium(viewport={"width": 1300, "height": 1000}, accept_downloads=True) as ctx:
        page = ctx.new_page()
        page.set_default_timeout(90_000)
        login(page, server.base_url)
        page.goto(f"{server.base_url}/sessions/{sid}/trials/0")
        page.get_by_test_id("replay-play").click()
        frame = page.frame_locator("[data-testid=replay-frame]")
        frame.locator("canvas").first.wait_for(state="visible")
        scrub = frame.locator("input[type=range], [role=slider]").first
        scrub.wait_for(state="attached")
        before, after = _scrub_advances(scrub, page)
        assert after > before
        shot = page.get_by_test_id("replay-frame").screenshot(
            timeout=90_000, path=str(tmp_path / "replay-panel.png")
        )
        assert not_blank(shot)
        with page.expect_download() as download:
            page.get_by_test_id("replay-download").click()
        saved = tmp_path / "downloaded.html"
        download.value.save_as(saved)
        assert "__VISER_EMBED_DATA__" in saved.read_text()


def test_patient_page_downloads_the_progress_report_and_shows_unassisted_errors(
    server: Server, tmp_path: Path
) -> None:
    require_dashboard()
    from pypdf import PdfReader

    c = server.client()
    r = c.post("/api/patients", json={"code": "E2E-REPORT", "affected_side": "left"})
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    # a planar_fes session with unassisted tracking at its start and end
    protocol = {"trials": 1, "tasks": [{"angle_deg": 20, "speed": "fast"}], "rest_s": 0}
    sid = _completed_batch_session(c, pid, "planar_fes", protocol)
    tracking = c.get(f"/api/patients/{pid}/unassisted-tracking").json()["data"][0]
    with chromium(accept_downloads=True) as ctx:
        page = ctx.new_page()
        page.set_default_timeout(60_000)
        login(page, server.base_url)
        page.goto(f"{server.base_url}/patients/{pid}?tab=sessions")
        panel = page.get_by_test_id("patient-unassisted")
        panel.wait_for()
        for block in ("start", "end"):
            cell = page.get_by_test_id(f"unassisted-{sid}-{block}-mean")
            assert cell.inner_text() == f"{tracking[f'{block}_mean']:.1f}"
            row = page.get_by_test_id(f"unassisted-{sid}-{block}").inner_text()
            for task in tracking[block]:
                assert f"{task['rms_error']:.1f}" in row
        assert "40 deg line, slow (7.5 s)" in panel.inner_text()  # the kind's task title
        panel.screenshot(path=str(tmp_path / "patient-unassisted.png"))
        # the assisted trial's angle plots: side by side, drawn at the page's text size
        trials = c.get(f"/api/sessions/{sid}/trials").json()["data"]
        assisted = next(t["index"] for t in trials if t["label"] == "assisted")
        page.goto(f"{server.base_url}/sessions/{sid}/trials/{assisted}")
        boxes = []
        for joint in ("shoulder", "elbow"):
            svg = page.get_by_test_id(f"planar-fes-{joint}").locator("svg")
            svg.wait_for()
            boxes.append(svg.bounding_box())
        assert all(b is not None and 400 < b["width"] <= 728.5 for b in boxes), boxes
        assert boxes[0] is not None and boxes[1] is not None
        assert abs(boxes[0]["y"] - boxes[1]["y"]) < 1 and boxes[1]["x"] > boxes[0]["x"]
        # the finished session's summary plots the error over the assisted trials only
        # (not the identification trial, nor the unassisted tests around them)
        labels = [t["label"] for t in trials]
        assert "identification" in labels
        blocks = [t["block"] for t in trials]
        page.goto(f"{server.base_url}/sessions/{sid}")
        rms = page.get_by_test_id("summary-error-chart")
        rms.wait_for()
        page.wait_for_function(
            "n => Number(document.querySelector('[data-testid=summary-error-chart]')"
            "?.getAttribute('data-points')) === n",
            arg=blocks.count("assisted"),
        )
        page.goto(f"{server.base_url}/patients/{pid}")
        patient_tab(page, "sessions")
        panel.wait_for()
        patient_tab(page, "exports")
        with page.expect_download() as download:
            page.get_by_test_id("report-pdf").click()
        saved = tmp_path / download.value.suggested_filename
        download.value.save_as(saved)
    assert saved.name == "report-E2E-REPORT.pdf"
    text = "\n".join(p.extract_text() for p in PdfReader(saved).pages)
    assert "Progress report: patient E2E-REPORT" in text
