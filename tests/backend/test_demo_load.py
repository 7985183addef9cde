"""`rehab demo` sets planar_hybrid's load from the recorded baseline FMA-UE (tracker #14).

A therapist knows the baseline assessment, not the virtual patient's drawn impairment:
the robot assists along the path for a score at or below ASSIST_AT_OR_BELOW_FMA_UE (the
top of the "severe" level), the patient works against the load above it.
"""

from __future__ import annotations

import io
from dataclasses import replace

import pytest
from fastapi.testclient import TestClient

from backend.reports import demo


@pytest.mark.parametrize(
    ("score", "load_kind"),
    [(demo.ASSIST_AT_OR_BELOW_FMA_UE, "assist"), (demo.ASSIST_AT_OR_BELOW_FMA_UE + 1, "resist")],
)
def test_the_load_follows_the_baseline_score_not_the_drawn_impairment(
    score: int, load_kind: str
) -> None:
    # the same score gives the same load whatever impairment the patient was drawn with
    for impairment in (0.2, 0.5, 0.9):
        p = replace(demo.PATIENTS[2], impairment=impairment)
        proto = demo._protocol_for("planar_hybrid", p, impairment, 7, score)
        assert proto["mode"] == "active" and proto["load_kind"] == load_kind


def test_no_recorded_baseline_means_the_robot_assists() -> None:
    proto = demo._protocol_for("planar_hybrid", demo.PATIENTS[0], 0.35, 7, None)
    assert proto["load_kind"] == "assist"


def test_the_demo_reads_the_baseline_it_recorded(
    app_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sqlalchemy import select

    from backend import db as dbmod
    from backend.patients.models import Patient
    from backend.sessions.models import RehabSession

    # one short session for each of the first three patients (DEMO-03 is planar_hybrid's)
    monkeypatch.setattr(demo, "SESSIONS", 1)
    monkeypatch.setitem(demo.DEMO_PROTOCOL, "trials", 1)
    with dbmod.get_sessionmaker()() as db:
        demo.run_demo(db=db, out=io.StringIO(), patients=3)
        scores: dict[str, int | None] = {}
        hybrid = []
        for code in ("DEMO-01", "DEMO-02", "DEMO-03"):
            patient = db.scalar(select(Patient).where(Patient.code == code))
            assert patient is not None
            scores[code] = demo.baseline_fma_ue(db=db, patient_id=patient.id)
            (session,) = db.scalars(
                select(RehabSession).where(RehabSession.patient_id == patient.id)
            )
            if session.kind == "planar_hybrid":
                hybrid.append(code)
                score = scores[code]
                assert score is not None and score <= demo.ASSIST_AT_OR_BELOW_FMA_UE
                assert session.protocol["load_kind"] == "assist"
        assert hybrid == ["DEMO-03"]
        # the recorded totals are the demo's derived baselines, mild to severe
        first, second, third = (scores[c] for c in ("DEMO-01", "DEMO-02", "DEMO-03"))
        assert first is not None and second is not None and third is not None
        assert first > second > third
