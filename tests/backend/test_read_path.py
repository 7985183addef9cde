"""``GET /api/sessions/{id}`` (issue 20): the state read costs one statement and answers
exactly what the ORM row's ``SessionRead`` did.

The permitted read of a cached login (PostgreSQL) selects only the columns the answer,
the access check and the e-stop path's route need, in one statement; its JSON must be
byte for byte the serialisation of ``service.session_read`` of the full ORM row (the
route's answer before), for a running, a finished and an e-stopped session, on every
backend. The checks stay: ``no-store``, 401 without a login, 404 out of reach (audited),
a researcher's granted sites, the documented security schemes.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, event, select

from backend import db as database
from backend.audit.models import AuditEvent
from backend.auth.models import User
from backend.auth.service import create_user, default_site
from backend.reports.synthetic import make_history
from backend.sessions import estop, service
from backend.sessions.models import RehabSession
from backend.sites.models import Site, SiteGrant
from tests.backend.test_auth import login

PASSWORD = "read-path-password-1"

STATES: dict[str, dict[str, Any]] = {
    "running": {
        "status": "running",
        "started_at": datetime(2026, 9, 1, 10, 0, 1, 250000, tzinfo=UTC),
        "worker_id": "worker-7",
        "lease_until": datetime(2026, 9, 1, 10, 1, tzinfo=UTC),
        "viewer_address": "127.0.0.1:8099",
        "control_address": "127.0.0.1:8100",
        "control_secret": "s" * 64,
        "controller_state": b"\x00" * 4096,
        "current_trial": 1,
        "trials_done": 1,
        "detail": 'ünïcode "quoted" detail',
    },
    "completed": {
        "status": "completed",
        "started_at": datetime(2026, 9, 1, 10, 0, tzinfo=UTC),
        "finished_at": datetime(2026, 9, 1, 10, 30, tzinfo=UTC),
        "viewer_address": "127.0.0.1:8099",  # not live: no viewer_url
        "trials_done": 3,
    },
    "estopped": {
        "status": "estopped",
        "started_at": datetime(2026, 9, 1, 10, 0, tzinfo=UTC),
        "worker_id": "worker-7",
        "viewer_address": "127.0.0.1:8099",
        "control_address": "127.0.0.1:8100",
        "control_secret": "e" * 64,
        "detail": "e-stop by admin@example.org",
    },
}


@pytest.fixture
def world(app_client: TestClient) -> dict[str, Any]:
    with database.get_sessionmaker()() as db:
        site = default_site(db=db)
        other = Site(code="ELSE", name="Elsewhere")
        db.add(other)
        db.commit()
        for email, role, site_id in (
            ("r@here.example.org", "researcher", site.id),
            ("r@else.example.org", "researcher", other.id),
            ("g@else.example.org", "researcher", other.id),
        ):
            create_user(db=db, email=email, password=PASSWORD, role=role, site_id=site_id)
        granted = db.scalar(select(User.id).where(User.email == "g@else.example.org"))
        db.add(SiteGrant(user_id=granted, site_id=site.id))
        patient = make_history(db, site_id=site.id, sessions=1, trials=1, samples_per_trial=10)
        ids: dict[str, int] = {}
        for name, values in STATES.items():
            row = RehabSession(
                patient_id=patient.id,
                kind="exo3d_fes",
                pacing="live",
                protocol={"trials": 3, "support_fraction": 0.25, "nested": {"b": [1, 2.5]}},
                error_unit="rad",
                trials_total=3,
                created_at=datetime(2026, 9, 1, 9, 59, 59, 999999, tzinfo=UTC),
                **values,
            )
            db.add(row)
            db.flush()
            ids[name] = row.id
        db.commit()
    client: TestClient = app_client

    def bearer(email: str) -> dict[str, str]:
        token = login(client, email, PASSWORD)
        client.cookies.clear()
        return {"Authorization": f"Bearer {token}"}

    admin = {"Authorization": f"Bearer {login(client)}"}
    client.cookies.clear()
    return {
        "client": client,
        "ids": ids,
        "admin": admin,
        "here": bearer("r@here.example.org"),
        "else": bearer("r@else.example.org"),
        "granted": bearer("g@else.example.org"),
    }


def old_answer(session_id: int) -> bytes:
    """What the route answered before: ``SessionRead`` of the full ORM row, as JSON."""
    with database.get_sessionmaker()() as db:
        row = db.get(RehabSession, session_id)
        assert row is not None
        return service.session_read(row).model_dump_json().encode()


@contextmanager
def statements() -> Iterator[list[str]]:
    """Every statement any engine sends (the state reads have a pool of their own)."""
    sent: list[str] = []

    def count(_conn: Any, _cursor: Any, statement: str, *_args: Any) -> None:
        sent.append(statement)

    event.listen(Engine, "before_cursor_execute", count)
    try:
        yield sent
    finally:
        event.remove(Engine, "before_cursor_execute", count)


@pytest.mark.parametrize("state", list(STATES))
def test_the_answer_is_byte_for_byte_the_orm_rows_read(world: dict[str, Any], state: str) -> None:
    c, sid = world["client"], world["ids"][state]
    expected = old_answer(sid)
    for _ in range(2):  # a cold token cache (ordinary path), then a warm one
        r = c.get(f"/api/sessions/{sid}", headers=world["admin"])
        assert r.status_code == 200, r.text
        assert r.content == expected
        assert r.headers["Cache-Control"] == "no-store" and "ETag" not in r.headers
        assert r.headers["content-type"] == "application/json"
    body = r.json()
    assert body["status"] == state
    assert (body["viewer_url"] is not None) == (state != "completed")
    assert "control_secret" not in body and "controller_state" not in body
    # a live session's read keeps the e-stop path's route warm; a finished one has none
    route = estop.cached_route(sid)
    if state == "completed":
        assert route is None
    else:
        assert route is not None and route.read is not None
        assert route.read.model_dump_json().encode() == expected
        assert route.control_secret == STATES[state]["control_secret"]
        assert route.control_address == STATES[state]["control_address"]
        assert route.status == state and route.study_id is None


def test_a_warm_read_is_one_statement_without_the_learning_memory(
    world: dict[str, Any],
) -> None:
    c, sid = world["client"], world["ids"]["running"]
    url = f"/api/sessions/{sid}"
    assert c.get(url, headers=world["admin"]).status_code == 200  # token cache warm
    with statements() as sent:
        r = c.get(url, headers=world["admin"])
    assert r.status_code == 200
    postgres = not database.get_settings().sqlalchemy_url.startswith("sqlite")
    if postgres:  # the permitted read's own pool: one statement, only what it needs
        assert len(sent) == 1, sent
        assert "controller_state" not in sent[0] and "process_pid" not in sent[0]
        assert "JOIN patient" in sent[0]
    else:  # SQLite: the ordinary path, the session and its site in one query too
        assert len(sent) == 1, sent
    # a researcher's granted sites: one statement more, on the same path
    assert c.get(url, headers=world["granted"]).status_code == 200
    with statements() as sent:
        assert c.get(url, headers=world["granted"]).status_code == 200
    assert len(sent) == 2, sent


def test_the_checks_stay(world: dict[str, Any]) -> None:
    c, sid = world["client"], world["ids"]["running"]
    url = f"/api/sessions/{sid}"
    expected = old_answer(sid)
    assert c.get(url).status_code == 401
    assert c.get(url, headers={"Authorization": "Bearer not-a-token"}).status_code == 401
    assert c.get(url, headers={"Authorization": "Basic abc"}).status_code == 401
    for _ in range(2):
        assert c.get(url, headers=world["here"]).content == expected  # own site
        assert c.get(url, headers=world["granted"]).content == expected  # granted site
        r = c.get(url, headers=world["else"])  # neither: out of reach, as if absent
        assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
        assert c.get("/api/sessions/999999", headers=world["admin"]).status_code == 404
    assert c.get("/api/sessions/0", headers=world["admin"]).status_code == 422
    with database.get_sessionmaker()() as db:
        refusals = db.scalars(
            select(AuditEvent).where(
                AuditEvent.action == "permission_denied", AuditEvent.object_id == str(sid)
            )
        ).all()
    assert len(refusals) == 2  # each 404 out of reach was audited


def test_a_cookie_caller_reads_without_the_csrf_header(world: dict[str, Any]) -> None:
    c, sid = world["client"], world["ids"]["estopped"]
    r = c.post("/api/auth/login", json={"email": "r@here.example.org", "password": PASSWORD})
    assert r.status_code == 200
    for _ in range(2):
        read = c.get(f"/api/sessions/{sid}")  # the cookie only: a safe method
        assert read.status_code == 200 and read.content == old_answer(sid)
    c.cookies.clear()


def test_the_document_still_names_both_login_schemes(app_client: TestClient) -> None:
    doc = app_client.get("/api/openapi.json").json()
    op = doc["paths"]["/api/sessions/{session_id}"]["get"]
    assert op["security"] == [{"bearer": []}, {"sessionCookie": []}]
    assert [p["name"] for p in op["parameters"]] == ["session_id"]
    assert op["parameters"][0]["schema"]["minimum"] == 1
    ok = op["responses"]["200"]["content"]["application/json"]["schema"]
    assert ok == {"$ref": "#/components/schemas/SessionRead"}
    assert {"bearer", "sessionCookie"} <= set(doc["components"]["securitySchemes"])
