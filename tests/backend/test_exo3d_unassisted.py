"""exo3d_fes with unassisted tracking runs its whole plan, and its unassisted start and end
errors reach the patient's unassisted-tracking endpoint and the PDF report (they used to
be read from planar_fes-only metrics, so exo3d's never did)."""

from __future__ import annotations

import io
from datetime import UTC, datetime

from fastapi.testclient import TestClient

from backend.reports.pdf import fmt
from tests.backend.clinic import make_clinic

PROTOCOL = {
    "trials": 1,
    "unassisted_tracking": True,
    "movement_s": 2.0,
    "padding_s": 0.5,
    "rest_s": 0.0,
}


def test_exo3d_unassisted_trials_reach_the_patient_page_and_the_report(
    app_client: TestClient,
) -> None:
    from backend import db as dbmod
    from backend.reports.demo import run_session
    from backend.sessions.models import RehabSession
    from sim.kinds import get_kind
    from sim.patient import ArmAnthropometrics

    site = make_clinic(app_client).a
    pid = site.patient["id"]
    r = app_client.post(
        "/api/sessions",
        json={"patient_id": pid, "kind": "exo3d_fes", "pacing": "batch", "protocol": PROTOCOL},
        headers=site.therapist,
    )
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["trials_total"] == 9  # 4 unassisted tests, 1 assisted trial, 4 tests
    with dbmod.get_sessionmaker()() as db:  # the one session loop, in-process (as `rehab demo`)
        row = db.get(RehabSession, sid)
        assert row is not None
        run_session(db=db, row=row, arm=ArmAnthropometrics(), day=datetime.now(UTC))

    trials = app_client.get(f"/api/sessions/{sid}/trials", headers=site.therapist).json()["data"]
    assert [t["label"] for t in trials] == ["unassisted"] * 4 + ["assisted"] + ["unassisted"] * 4
    tracking = app_client.get(
        f"/api/patients/{pid}/unassisted-tracking", headers=site.therapist
    ).json()["data"]
    assert [s["session_id"] for s in tracking] == [sid]
    got = tracking[0]
    declared = get_kind("exo3d_fes").unassisted_tasks
    for block, indices in (("start", [0, 1, 2, 3]), ("end", [5, 6, 7, 8])):
        assert [t["trial_index"] for t in got[block]] == indices
        assert [t["task"] for t in got[block]] == list(declared)
        assert [t["title"] for t in got[block]] == list(declared.values())
        assert [t["rms_error"] for t in got[block]] == [trials[i]["rms_error"] for i in indices]
    start_mean = sum(trials[i]["rms_error"] for i in range(4)) / 4
    assert got["start_mean"] == start_mean

    pdf = app_client.get(f"/api/patients/{pid}/report.pdf", headers=site.therapist)
    assert pdf.status_code == 200, pdf.text
    from pypdf import PdfReader

    text = "\n".join(p.extract_text() for p in PdfReader(io.BytesIO(pdf.content)).pages)
    assert "no unassisted trials" not in text
    assert fmt(start_mean) in text and fmt(got["end_mean"]) in text
