"""No N+1 on the list routes: the SQL statements of a list do not grow with its rows.

Each route is read once with 1 row and once with 20 (after a first read that warms the
token cache), counting every statement the engine sends (``before_cursor_execute``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from backend import db as database
from backend.auth.service import create_user, default_site
from backend.reports.synthetic import make_history
from backend.sessions.models import SessionEvent
from tests.backend.test_auth import login


@pytest.fixture
def admin(app_client: TestClient) -> TestClient:
    token = login(app_client)
    app_client.cookies.clear()
    app_client.headers["Authorization"] = f"Bearer {token}"
    return app_client


@contextmanager
def counting() -> Iterator[list[str]]:
    statements: list[str] = []

    def count(_conn: Any, _cursor: Any, statement: str, *_args: Any) -> None:
        statements.append(statement)

    engine = database.get_engine()
    event.listen(engine, "before_cursor_execute", count)
    try:
        yield statements
    finally:
        event.remove(engine, "before_cursor_execute", count)


def statements_of(client: TestClient, url: str, rows: int) -> list[str]:
    client.get(url).raise_for_status()  # the token cache is warm, the statements cached
    with counting() as statements:
        r = client.get(url)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["count"] == rows and len(body["data"]) == rows, body
    return statements


def history(code: str, sessions: int = 1, trials: int = 1) -> tuple[int, list[int]]:
    """A patient with ``sessions`` completed sessions of ``trials`` trials; ids."""
    with database.get_sessionmaker()() as db:
        patient = make_history(
            db,
            site_id=default_site(db=db).id,
            code=code,
            sessions=sessions,
            trials=trials,
            samples_per_trial=10,
        )
        from sqlalchemy import select

        from backend.sessions.models import RehabSession

        sids = list(
            db.scalars(
                select(RehabSession.id)
                .where(RehabSession.patient_id == patient.id)
                .order_by(RehabSession.id)
            )
        )
        return patient.id, sids


def events_of(session_id: int) -> int:
    with database.get_sessionmaker()() as db:
        return len(db.query(SessionEvent).filter(SessionEvent.session_id == session_id).all())


def add_events(session_id: int, n: int) -> None:
    with database.get_sessionmaker()() as db:
        for i in range(n):
            db.add(SessionEvent(session_id=session_id, kind="note", detail=f"event {i}"))
        db.commit()


def assert_flat(one: list[str], twenty: list[str], route: str) -> None:
    assert len(twenty) == len(one), (
        f"{route}: {len(one)} statements with 1 row, {len(twenty)} with 20:\n" + "\n".join(twenty)
    )


def test_patients_list(admin: TestClient) -> None:
    history("QC-1")
    one = statements_of(admin, "/api/patients", 1)
    for i in range(2, 21):
        history(f"QC-{i}")
    assert_flat(one, statements_of(admin, "/api/patients", 20), "GET /api/patients")


def test_patient_sessions(admin: TestClient) -> None:
    small, _ = history("QS-1", sessions=1)
    large, _ = history("QS-20", sessions=20)
    one = statements_of(admin, f"/api/patients/{small}/sessions", 1)
    twenty = statements_of(admin, f"/api/patients/{large}/sessions", 20)
    assert_flat(one, twenty, "GET /api/patients/{id}/sessions")


def test_session_trials(admin: TestClient) -> None:
    _, (small,) = history("QT-1", trials=1)
    _, (large,) = history("QT-20", trials=20)
    one = statements_of(admin, f"/api/sessions/{small}/trials", 1)
    twenty = statements_of(admin, f"/api/sessions/{large}/trials", 20)
    assert_flat(one, twenty, "GET /api/sessions/{id}/trials")


def test_session_events(admin: TestClient) -> None:
    _, (small,) = history("QE-1")
    _, (large,) = history("QE-20")
    add_events(large, 20 - events_of(large))
    assert events_of(small) == 1
    one = statements_of(admin, f"/api/sessions/{small}/events", 1)
    twenty = statements_of(admin, f"/api/sessions/{large}/events", 20)
    assert_flat(one, twenty, "GET /api/sessions/{id}/events")


def test_users_list(admin: TestClient) -> None:
    one = statements_of(admin, "/api/users", 1)  # the admin alone
    with database.get_sessionmaker()() as db:
        site = default_site(db=db).id
        for i in range(19):
            role = ("therapist", "researcher")[i % 2]
            create_user(
                db=db,
                email=f"user{i}@example.org",
                password="a-long-password-1",
                role=role,
                site_id=site,
            )
    assert_flat(one, statements_of(admin, "/api/users", 20), "GET /api/users")
