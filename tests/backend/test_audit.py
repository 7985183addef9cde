"""The audit trail: append-only by trigger, hash-chained, verified by `rehab audit verify`
(the keyed chain and its anchors: test_audit_chain.py; login limits: test_login_limits.py)."""

from __future__ import annotations

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from tests.backend.clinic import Clinic, make_clinic


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def _engine() -> sa.Engine:
    from backend.db import get_engine

    return get_engine()


def test_every_change_is_audited_with_old_and_new_values(
    app_client: TestClient, clinic: Clinic
) -> None:
    pid = clinic.a.patient["id"]
    r = app_client.patch(f"/api/patients/{pid}", json={"mass_kg": 70.5}, headers=clinic.a.therapist)
    assert r.status_code == 200
    assert (
        app_client.post(f"/api/patients/{pid}/archive", headers=clinic.a.therapist).status_code
        == 200
    )
    rows = app_client.get(
        "/api/audit", params={"object_type": "patient", "object_id": str(pid)}, headers=clinic.admin
    ).json()["data"]
    actions = [r["action"] for r in rows]
    assert actions == ["archive", "update", "create"]
    update = rows[1]
    assert update["old"] == {"mass_kg": None} and update["new"] == {"mass_kg": 70.5}
    assert update["user_email"] == "therapist.a@example.org"
    logins = app_client.get(
        "/api/audit", params={"action": "login", "limit": 2}, headers=clinic.admin
    ).json()
    assert logins["count"] >= 5 and len(logins["data"]) == 2


def test_the_database_refuses_update_and_delete_of_audit_rows(
    app_client: TestClient, clinic: Clinic
) -> None:
    with _engine().connect() as conn:
        for statement in ("UPDATE audit_event SET detail = 'x'", "DELETE FROM audit_event"):
            with pytest.raises(sa.exc.DBAPIError, match="append-only"):
                conn.execute(sa.text(statement))
            conn.rollback()
        if conn.dialect.name == "postgresql":
            with pytest.raises(sa.exc.DBAPIError, match="append-only"):
                conn.execute(sa.text("TRUNCATE audit_event"))
            conn.rollback()
        assert conn.execute(sa.text("SELECT count(*) FROM audit_event")).scalar_one() > 10


def _tamper(statement: str) -> None:
    """What an attacker with database access does: switch the trigger off, edit, restore."""
    with _engine().begin() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(sa.text("ALTER TABLE audit_event DISABLE TRIGGER USER"))
            conn.execute(sa.text(statement))
            conn.execute(sa.text("ALTER TABLE audit_event ENABLE TRIGGER USER"))
        else:
            conn.execute(sa.text("DROP TRIGGER audit_event_no_update"))
            conn.execute(sa.text("DROP TRIGGER audit_event_no_delete"))
            conn.execute(sa.text(statement))


@pytest.mark.parametrize(
    "statement",
    [
        "UPDATE audit_event SET new = NULL WHERE seq = 4",
        "UPDATE audit_event SET user_email = 'someone.else@example.org' WHERE seq = 4",
        "DELETE FROM audit_event WHERE seq = 4",
    ],
)
def test_audit_verify_passes_on_real_history_and_names_the_first_altered_row(
    app_client: TestClient, clinic: Clinic, capsys: pytest.CaptureFixture[str], statement: str
) -> None:
    from backend.cli import main

    assert main(["audit", "verify"]) == 0
    assert "intact" in capsys.readouterr().out
    _tamper(statement)
    assert main(["audit", "verify"]) == 1
    err = capsys.readouterr().err
    expected = "seq 5" if statement.startswith("DELETE") else "seq 4"
    assert expected in err, err


def _append_audit_rows(url: str, n: int, start_at: float) -> int:
    """In a separate process: ``n`` audit-only writes; returns how many failed."""
    import os
    import time

    os.environ["REHAB_DATABASE_URL"] = url
    os.environ["REHAB_ENV"] = "test"
    from backend import db
    from backend.audit.service import commit_with

    while time.time() < start_at:  # all processes start writing together
        time.sleep(0.001)
    failed = 0
    for i in range(n):
        with db.get_sessionmaker()() as s:
            try:
                commit_with(db=s, action="login", object_type="user", detail=f"{os.getpid()} {i}")
            except Exception:
                failed += 1
    return failed


def test_writers_in_separate_processes_never_chain_to_the_same_row(
    app_client: TestClient, database_url: str
) -> None:
    """The API and `rehab create-user` (or two API processes) append at the same time."""
    import time
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from backend import db
    from backend.audit.models import AuditEvent
    from backend.audit.service import verify

    with db.get_sessionmaker()() as s:
        before = s.scalar(sa.select(sa.func.count()).select_from(AuditEvent)) or 0
    n, procs = 40, 3
    with ProcessPoolExecutor(procs, mp_context=get_context("spawn")) as pool:
        start_at = time.time() + 2.0
        failed = list(
            pool.map(_append_audit_rows, [database_url] * procs, [n] * procs, [start_at] * procs)
        )
    assert failed == [0] * procs
    with db.get_sessionmaker()() as s:
        result = verify(db=s)
    assert result.ok, result
    assert result.rows == before + n * procs
