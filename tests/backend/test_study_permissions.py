"""Who controls which session (#16): researchers control the sessions of their own site's
studies' virtual patients and never a clinical session; therapists and admins keep what
they had. The ordinary control path (queued sessions) and the e-stop's fast path (a live
session, its cached route carrying the patient's study) both, for each role and kind."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from backend.auth.cache import CachedLogin
from backend.auth.models import AuthToken, User
from backend.sessions import estop
from tests.backend.clinic import Clinic, make_clinic
from tests.backend.test_estop_path import FakeProcess, _live

pytestmark = pytest.mark.usefixtures("app_client")

#: one assisted trial of a short movement: nothing runs here (no worker), the rows matter
SHORT = {"trials": 1, "movement_s": 2.0, "padding_s": 0.0, "rest_s": 0.0}


def study_body(**extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "who controls",
        "population": {"preset": "chronic_stroke", "seed": 5},
        "n_patients": 2,
        "arms": [
            {"name": "phase lead", "kind": "exo3d_fes", "protocol": dict(SHORT)},
            {"name": "newton", "kind": "exo3d_fes", "protocol": {**SHORT, "algorithm": "newton"}},
        ],
        "sessions_per_patient": 1,
        "outcomes": ["fmaue"],
    }
    body.update(extra)
    return body


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def study_sessions(client: TestClient, headers: dict[str, str]) -> list[int]:
    """A new study of the researcher's site; the ids of its (queued) sessions."""
    r = client.post("/api/studies", json=study_body(), headers=headers)
    assert r.status_code == 201, r.text
    ids = []
    for p in r.json()["patients"]:
        listed = client.get(f"/api/patients/{p['patient_id']}/sessions", headers=headers)
        assert listed.status_code == 200, listed.text
        ids += [s["id"] for s in listed.json()["data"]]
    assert len(ids) == 2
    return ids


def who(clinic: Clinic, name: str) -> dict[str, str]:
    return {
        "admin": clinic.admin,
        "therapist_a": clinic.a.therapist,
        "therapist_b": clinic.b.therapist,
        "researcher_a": clinic.a.researcher,
        "researcher_b": clinic.b.researcher,
        "researcher_ab": clinic.researcher_ab,  # of site A, granted a read of site B
    }[name]


def permission_denials(session_id: int) -> list[str]:
    from backend.audit.models import AuditEvent
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        rows = db.scalars(
            select(AuditEvent).where(
                AuditEvent.action == "permission_denied",
                AuditEvent.object_type == "session",
                AuditEvent.object_id == str(session_id),
            )
        )
        return [str(r.detail) for r in rows]


# (role, session kind) -> status; the detail a 403 must carry
MATRIX: list[tuple[str, str, int, str]] = [
    ("admin", "clinical_a", 200, ""),
    ("admin", "study_a", 200, ""),
    ("therapist_a", "clinical_a", 200, ""),
    ("therapist_a", "study_a", 200, ""),  # therapists keep what they have at their site
    ("therapist_b", "clinical_a", 404, ""),
    ("therapist_b", "study_a", 404, ""),
    ("researcher_a", "clinical_a", 403, "is a clinical session"),
    ("researcher_a", "study_a", 200, ""),
    ("researcher_b", "clinical_a", 404, ""),  # another site's sessions: as if absent
    ("researcher_b", "study_a", 404, ""),
    ("researcher_ab", "clinical_b", 403, "is a clinical session"),  # granted: reads only
    ("researcher_ab", "study_b", 403, "of another site"),  # a granted site's study
    ("researcher_ab", "study_a", 200, ""),  # a study of the researcher's own site
]


@pytest.mark.parametrize(("role", "kind", "status", "detail"), MATRIX)
def test_each_role_controls_the_sessions_it_may_and_no_other(
    app_client: TestClient, clinic: Clinic, role: str, kind: str, status: int, detail: str
) -> None:
    sessions = {
        "clinical_a": clinic.a.session["id"],
        "clinical_b": clinic.b.session["id"],
        "study_a": study_sessions(app_client, clinic.a.researcher)[0],
        "study_b": study_sessions(app_client, clinic.b.researcher)[0],
    }
    sid = sessions[kind]
    r = app_client.post(
        f"/api/sessions/{sid}/control", json={"command": "stop"}, headers=who(clinic, role)
    )
    assert r.status_code == status, r.text
    if status == 200:
        assert r.json()["status"] == "stopped"  # a queued session stops before it starts
    elif status == 403:
        assert detail in r.json()["detail"], r.json()
        assert any(detail in d for d in permission_denials(sid))  # refusals are audited
    # the session is untouched by a refusal
    state = app_client.get(f"/api/sessions/{sid}", headers=clinic.admin).json()["status"]
    assert state == ("stopped" if status == 200 else "queued")


def test_a_researcher_stops_their_studys_sessions_and_it_is_audited_under_their_name(
    app_client: TestClient, clinic: Clinic
) -> None:
    from backend.audit.models import AuditEvent
    from backend.db import get_sessionmaker

    first, second = study_sessions(app_client, clinic.a.researcher)
    for sid, command in ((first, "estop"), (second, "stop")):  # queued: both latch a stop
        r = app_client.post(
            f"/api/sessions/{sid}/control", json={"command": command}, headers=clinic.a.researcher
        )
        assert r.status_code == 200, r.text
        assert r.json()["status"] == "stopped" and r.json()["ack"]["latched"] is True
    me = app_client.get("/api/auth/me", headers=clinic.a.researcher).json()
    with get_sessionmaker()() as db:
        rows = list(
            db.scalars(
                select(AuditEvent).where(
                    AuditEvent.action == "session_control",
                    AuditEvent.object_id.in_([str(first), str(second)]),
                )
            )
        )
    assert sorted(r.new["command"] for r in rows) == ["estop", "stop"]
    assert {r.user_id for r in rows} == {me["id"]}


# ------------------------------------------------------------------ the e-stop fast path


@pytest.fixture
def live_study(app_client: TestClient, clinic: Clinic) -> Iterator[tuple[int, FakeProcess]]:
    sid = study_sessions(app_client, clinic.a.researcher)[0]
    proc = _live(sid)
    yield sid, proc
    proc.endpoint.close()


@pytest.fixture
def live_clinical(clinic: Clinic) -> Iterator[tuple[int, FakeProcess]]:
    sid = clinic.a.session["id"]
    proc = _live(sid)
    yield sid, proc
    proc.endpoint.close()


class OrdinaryPath:
    """Counts the calls of the control route's ordinary path (``router._control``)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        from backend.sessions import router

        self.calls = 0
        real = router._control

        def counted(*args: Any) -> Any:
            self.calls += 1
            return real(*args)

        monkeypatch.setattr(router, "_control", counted)


def test_the_cached_route_carries_the_study_of_the_sessions_patient(
    app_client: TestClient,
    clinic: Clinic,
    live_study: tuple[int, FakeProcess],
    live_clinical: tuple[int, FakeProcess],
) -> None:
    study_sid, clinical_sid = live_study[0], live_clinical[0]
    study_id = app_client.get("/api/studies", headers=clinic.a.researcher).json()["items"][0]["id"]
    for sid in (study_sid, clinical_sid):
        assert app_client.get(f"/api/sessions/{sid}", headers=clinic.admin).status_code == 200
    study_route, clinical_route = estop.cached_route(study_sid), estop.cached_route(clinical_sid)
    assert study_route is not None and study_route.study_id == study_id
    assert clinical_route is not None and clinical_route.study_id is None
    # and when the route is looked up (nothing cached), the same
    estop.reset()
    loaded = estop.load_route(study_sid)
    assert loaded is not None and loaded.study_id == study_id
    assert estop.load_route(clinical_sid).study_id is None  # type: ignore[union-attr]


def test_a_researcher_estops_a_live_study_session_on_the_fast_path(
    app_client: TestClient,
    clinic: Clinic,
    live_study: tuple[int, FakeProcess],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sid, proc = live_study
    ordinary = OrdinaryPath(monkeypatch)
    app_client.get(f"/api/sessions/{sid}", headers=clinic.a.researcher)  # the page reads it
    r = app_client.post(
        f"/api/sessions/{sid}/control", json={"command": "estop"}, headers=clinic.a.researcher
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["status"] == "estopped" and body["ack"]["zeroed_at"] is not None
    assert body["ack"]["audit"] == "written"
    assert ordinary.calls == 0  # delivered from the cached route, not the ordinary path
    me = app_client.get("/api/auth/me", headers=clinic.a.researcher).json()
    assert [(c, u) for c, u, _ in proc.received] == [("estop", me["id"])]


@pytest.mark.parametrize("command", ["pause", "resume", "stop"])
def test_a_researcher_pauses_resumes_and_stops_a_live_study_session(
    app_client: TestClient, clinic: Clinic, live_study: tuple[int, FakeProcess], command: str
) -> None:
    sid, proc = live_study
    r = app_client.post(
        f"/api/sessions/{sid}/control", json={"command": command}, headers=clinic.a.researcher
    )
    assert r.status_code == 200, r.text
    assert [c for c, _, _ in proc.received] == [command]  # it reached the session process


@pytest.mark.parametrize("command", ["estop", "pause", "stop"])
def test_a_researcher_never_controls_a_live_clinical_session(
    app_client: TestClient,
    clinic: Clinic,
    live_clinical: tuple[int, FakeProcess],
    monkeypatch: pytest.MonkeyPatch,
    command: str,
) -> None:
    sid, proc = live_clinical
    ordinary = OrdinaryPath(monkeypatch)
    app_client.get(f"/api/sessions/{sid}", headers=clinic.a.researcher)  # route cached
    r = app_client.post(
        f"/api/sessions/{sid}/control", json={"command": command}, headers=clinic.a.researcher
    )
    assert r.status_code == 403, r.text
    assert "is a clinical session" in r.json()["detail"]
    assert proc.received == []  # nothing reached the process
    assert ordinary.calls == 1  # the fast path refused it: the ordinary path answered
    assert any("is a clinical session" in d for d in permission_denials(sid))


def test_a_therapist_still_estops_a_live_study_session_on_the_fast_path(
    app_client: TestClient,
    clinic: Clinic,
    live_study: tuple[int, FakeProcess],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sid, proc = live_study
    ordinary = OrdinaryPath(monkeypatch)
    app_client.get(f"/api/sessions/{sid}", headers=clinic.a.therapist)
    r = app_client.post(
        f"/api/sessions/{sid}/control", json={"command": "estop"}, headers=clinic.a.therapist
    )
    assert r.status_code == 200, r.text
    assert ordinary.calls == 0 and [c for c, _, _ in proc.received] == ["estop"]


# ------------------------------------------------------------------ estop.may_control


def login(role: str, site_id: int = 1, *, active: bool = True) -> CachedLogin:
    user = User(id=3, email=f"{role}@example.org", role=role, site_id=site_id, is_active=active)
    return CachedLogin(user=user, token=AuthToken(user_id=3), at=0.0)


@pytest.mark.parametrize(
    ("who_", "site_id", "study_id", "allowed"),
    [
        (login("researcher", 1), 1, 7, True),  # a study of the researcher's site
        (login("researcher", 1), 1, None, False),  # a clinical session
        (login("researcher", 1), 2, 7, False),  # a study of another site
        (login("researcher", 1), None, 7, False),
        (login("researcher", 1, active=False), 1, 7, False),  # deactivated, still cached
        (login("therapist", 1), 1, 7, True),  # therapists keep their site's sessions
        (login("therapist", 1), 2, 7, False),
        (login("admin", 1), 2, 7, True),
    ],
)
def test_may_control_gives_researchers_their_studies_sessions_only(
    who_: CachedLogin, site_id: int | None, study_id: int | None, allowed: bool
) -> None:
    assert estop.may_control(who_, site_id, study_id) is allowed
