"""ILC warm start across a patient's sessions: the backend hands a session the learned
memory of the patient's last session of the kind (``station_context``), the session
process records what carried over; with the protocol's ``ilc_warm_start`` off it does not.
"""

from __future__ import annotations

from datetime import timedelta
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.db import get_sessionmaker, utcnow
from backend.identification import service as identification
from backend.sessions.models import RehabSession
from backend.worker.session_process import encode_state
from sim.station import WARM_START_CONTEXT_KEY
from tests.backend.clinic import Clinic, make_clinic
from tests.backend.test_worker import create_patient, session, start_session
from tests.conftest import Server, wait_for

#: short exoskeleton trials (6 s), no rest: the sessions run in seconds
SHORT = {"movement_s": 4.0, "padding_s": 1.0, "rest_s": 0.0}


def _run(c: httpx.Client, patient_id: int, trials: int, **protocol: object) -> int:
    # on unless the test says otherwise (the protocol's default is off)
    protocol = {"ilc_warm_start": True, **protocol}
    sid = start_session(c, patient_id, "batch", trials=trials, **SHORT, **protocol)
    done = wait_for(
        lambda: session(c, sid)["status"] in ("completed", "failed") and session(c, sid),
        what=f"session {sid} end",
    )
    assert done["status"] == "completed", done
    return sid


def _first_error(c: httpx.Client, sid: int) -> float:
    trials = c.get(f"/api/sessions/{sid}/trials").json()["data"]
    return float(trials[0]["rms_error"])


def _warm_notes(c: httpx.Client, sid: int) -> list[str]:
    events = c.get(f"/api/sessions/{sid}/events").json()["data"]
    return [e["detail"] for e in events if e["kind"] == identification.WARM_START_EVENT]


def test_the_second_session_starts_from_the_firsts_learning(server: Server) -> None:
    c = server.client()
    patient = create_patient(c, "W-WARM")
    first = _run(c, patient, 3)
    assert _warm_notes(c, first) == [
        "ILC cold start on front_0.8: no earlier session's learned input was given"
    ]
    second = _run(c, patient, 1)
    (note,) = _warm_notes(c, second)
    assert note.startswith("ILC warm start on front_0.8"), note
    cold_error, warm_error = _first_error(c, first), _first_error(c, second)
    assert warm_error < 0.6 * cold_error, (cold_error, warm_error)

    off = _run(c, patient, 1, ilc_warm_start=False)
    assert _warm_notes(c, off) == ["ILC cold start on front_0.8: ilc_warm_start is off"]
    # the same patient, protocol and seed: PD feedback alone, as in the first session
    assert _first_error(c, off) == pytest.approx(cold_error, rel=1e-9)

    other = _run(c, patient, 1, task="side")
    (note,) = _warm_notes(c, other)
    assert "another task (front_0.8)" in note, note


# ---------------------------------------------------------------- which session is "last"
@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def _stored(
    patient_id: int, kind: str, status: str, trials_done: int, hours_ago: float, marker: float
) -> int:
    """A finished session row with a controller memory that names it (``marker``)."""
    with get_sessionmaker()() as db:
        row = RehabSession(
            patient_id=patient_id,
            kind=kind,
            pacing="batch",
            protocol={},
            status=status,
            trials_total=5,
            trials_done=trials_done,
            started_at=utcnow() - timedelta(hours=hours_ago),
            controller_state=encode_state({"marker": np.array([marker])}),
        )
        db.add(row)
        db.commit()
        return int(row.id)


def _context(patient_id: int, session_id: int | None = None) -> dict[str, Any]:
    with get_sessionmaker()() as db:
        return identification.station_context(
            db=db, patient_id=patient_id, kind="exo3d_fes", session_id=session_id, warm_start=True
        )


def test_the_context_carries_the_last_completed_or_interrupted_session(
    app_client: TestClient, clinic: Clinic
) -> None:
    patient = int(clinic.a.patient["id"])
    assert WARM_START_CONTEXT_KEY not in _context(patient)
    old = _stored(patient, "exo3d_fes", "completed", 5, 48.0, 1.0)
    assert _context(patient)[f"{WARM_START_CONTEXT_KEY}_session_id"] == old
    # newer, but not what a session learned from: no trial, stopped, failed, another kind
    _stored(patient, "exo3d_fes", "interrupted", 0, 30.0, 2.0)
    _stored(patient, "exo3d_fes", "stopped", 3, 20.0, 3.0)
    _stored(patient, "exo3d_fes", "failed", 2, 10.0, 4.0)
    _stored(patient, "planar_fes", "completed", 5, 5.0, 5.0)
    context = _context(patient)
    assert context[f"{WARM_START_CONTEXT_KEY}_session_id"] == old
    np.testing.assert_array_equal(context[WARM_START_CONTEXT_KEY]["marker"], [1.0])
    # interrupted after trials: its learning counts, and it is the newest
    cut = _stored(patient, "exo3d_fes", "interrupted", 2, 2.0, 6.0)
    context = _context(patient)
    assert context[f"{WARM_START_CONTEXT_KEY}_session_id"] == cut
    np.testing.assert_array_equal(context[WARM_START_CONTEXT_KEY]["marker"], [6.0])
    # the session being set up (a resume of ``cut``) is never its own predecessor
    assert _context(patient, session_id=cut)[f"{WARM_START_CONTEXT_KEY}_session_id"] == old
