"""The e-stop path: not behind the request pool, delivered before the audit row, the
audit row held while the database is down, and through the endpoint when Redis is down.

A real session endpoint (``backend.worker.bus.SessionEndpoint``, the session process's
end of the bus) stands in for the session process: the tests record what reached it
and in which order against the database writes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import anyio.to_thread
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update
from sqlalchemy.exc import OperationalError

from backend.worker import bus
from tests.backend.clinic import Clinic, make_clinic

pytestmark = pytest.mark.usefixtures("app_client")


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


@dataclass
class FakeProcess:
    """The bus end of a session process: zeroes its 'commands' on e-stop, says so."""

    endpoint: bus.SessionEndpoint
    received: list[tuple[str, int | None, float]] = field(default_factory=list)
    commands: dict[str, float] = field(default_factory=lambda: {"deltoid_us": 120.0})
    request_ids: list[str | None] = field(default_factory=list)

    def on_control(self, command: str, user_id: int | None) -> bus.Ack:
        from backend.observability import current_request_id

        self.received.append((command, user_id, time.monotonic()))
        self.request_ids.append(current_request_id())
        if command == "estop":
            self.commands = {k: 0.0 for k in self.commands}
            return {
                "ok": True,
                "status": "estopped",
                "commands": dict(self.commands),
                "received_at": time.time(),
                "zeroed_at": time.time(),
            }
        return {"ok": True, "status": "running"}


def _live(session_id: int, *, redis_url: str | None = None) -> FakeProcess:
    """Make ``session_id`` a running session whose process is a FakeProcess."""
    from backend.db import get_sessionmaker
    from backend.sessions.models import RehabSession

    secret = bus.new_secret()
    endpoint = bus.SessionEndpoint(session_id, redis_url, "127.0.0.1", secret)
    proc = FakeProcess(endpoint)
    address = endpoint.start(proc.on_control)
    with get_sessionmaker()() as db:
        db.execute(
            update(RehabSession)
            .where(RehabSession.id == session_id)
            .values(status="running", control_address=address, control_secret=secret)
        )
        db.commit()
    return proc


@pytest.fixture
def live(clinic: Clinic) -> Iterator[FakeProcess]:
    proc = _live(clinic.a.session["id"])
    yield proc
    proc.endpoint.close()


def _audit_rows(session_id: int) -> list[Any]:
    from backend.audit.models import AuditEvent
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        return list(
            db.scalars(
                select(AuditEvent).where(
                    AuditEvent.action == "session_control",
                    AuditEvent.object_id == str(session_id),
                )
            )
        )


def test_the_estop_reads_back_zero_and_is_audited_after_delivery(
    app_client: TestClient, clinic: Clinic, live: FakeProcess
) -> None:
    sid = clinic.a.session["id"]
    app_client.get(f"/api/sessions/{sid}", headers=clinic.a.therapist)  # the dashboard reads
    r = app_client.post(
        f"/api/sessions/{sid}/control",
        json={"command": "estop"},
        headers={**clinic.a.therapist, "X-Request-ID": "estop-test-1"},
    )
    assert r.status_code == 200, r.text
    assert live.request_ids == ["estop-test-1"]  # the request id reached the process
    body = r.json()
    assert body["status"] == "estopped"
    assert body["ack"]["commands"] == {"deltoid_us": 0.0}
    assert body["ack"]["zeroed_at"] is not None
    assert body["ack"]["audit"] == "written"
    assert body["ack"]["via"] == "endpoint"
    assert [c for c, _, _ in live.received] == ["estop"]
    me = app_client.get("/api/auth/me", headers=clinic.a.therapist).json()
    assert live.received[0][1] == me["id"]  # the process knows who pressed it
    rows = _audit_rows(sid)
    assert len(rows) == 1 and rows[0].new["command"] == "estop"


def test_the_estop_does_not_wait_for_the_request_thread_pool(
    app_client: TestClient, clinic: Clinic, live: FakeProcess, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every request thread is taken by a read that blocks: the e-stop still arrives."""
    from backend.sessions import router as sessions_router

    sid = clinic.a.session["id"]
    app_client.get(f"/api/sessions/{sid}", headers=clinic.a.therapist)
    release = threading.Event()
    blocked = threading.Event()
    read_done = threading.Event()
    real = sessions_router.service.events

    def slow_events(**kwargs: Any) -> Any:
        blocked.set()
        release.wait(20)
        read_done.set()
        return real(**kwargs)

    monkeypatch.setattr(sessions_router.service, "events", slow_events)

    async def one_thread() -> None:
        anyio.to_thread.current_default_thread_limiter().total_tokens = 1

    app_client.portal.call(one_thread)  # type: ignore[union-attr]
    reader = threading.Thread(
        target=lambda: app_client.get(f"/api/sessions/{sid}/events", headers=clinic.a.therapist)
    )
    reader.start()
    try:
        assert blocked.wait(10)

        r = app_client.post(
            f"/api/sessions/{sid}/control", json={"command": "estop"}, headers=clinic.a.therapist
        )
        # answered while the only request thread was still held by the read (on the
        # request pool, the e-stop would have waited for the read to give it up)
        assert not read_done.is_set()
        assert r.status_code == 200, r.text
        assert r.json()["ack"]["zeroed_at"] is not None
    finally:
        release.set()
        reader.join(10)

        async def restore() -> None:
            anyio.to_thread.current_default_thread_limiter().total_tokens = 40

        app_client.portal.call(restore)  # type: ignore[union-attr]


def test_with_the_database_down_the_audit_row_waits_in_memory(
    app_client: TestClient, clinic: Clinic, live: FakeProcess, monkeypatch: pytest.MonkeyPatch
) -> None:
    from backend.sessions import estop

    sid = clinic.a.session["id"]
    app_client.get(f"/api/sessions/{sid}", headers=clinic.a.therapist)
    real = estop._write_audit
    down = threading.Event()
    down.set()

    def write(entry: dict[str, Any]) -> None:
        if down.is_set():
            raise OperationalError("INSERT", {}, Exception("database unreachable"))
        real(entry)

    monkeypatch.setattr(estop, "_write_audit", write)
    r = app_client.post(
        f"/api/sessions/{sid}/control", json={"command": "estop"}, headers=clinic.a.therapist
    )
    assert r.status_code == 200, r.text
    assert r.json()["ack"]["audit"] == "queued"
    assert r.json()["ack"]["zeroed_at"] is not None  # delivered first, whatever the database
    assert estop.pending_audit_rows() == 1 and _audit_rows(sid) == []
    down.clear()  # the database returns
    assert estop.flush_pending() == 0
    assert len(_audit_rows(sid)) == 1


def test_an_estop_out_of_reach_is_refused_and_never_delivered(
    app_client: TestClient, clinic: Clinic, live: FakeProcess
) -> None:
    sid = clinic.a.session["id"]
    for headers, status in ((clinic.b.therapist, 404), (clinic.a.researcher, 403)):
        r = app_client.post(
            f"/api/sessions/{sid}/control", json={"command": "estop"}, headers=headers
        )
        assert r.status_code == status, r.text
    r = app_client.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
    assert r.status_code == 401
    assert live.received == []


def test_with_redis_down_a_scaled_estop_goes_through_the_endpoint() -> None:
    """Scaled mode, Redis unreachable: the command reaches the process directly."""
    dead_redis = "redis://127.0.0.1:1/0"
    secret = bus.new_secret()
    endpoint = bus.SessionEndpoint(7, dead_redis, "127.0.0.1", secret)
    proc = FakeProcess(endpoint)
    address = endpoint.start(proc.on_control)
    try:
        assert address is not None
        assert not endpoint.alive()  # rule 1 already holds the session: its bus is down
        ack = bus.send_control(
            session_id=7,
            control_address=address,
            redis_url=dead_redis,
            command="estop",
            secret=secret,
            user_id=3,
        )
        assert ack["ok"] and ack["via"] == "endpoint" and ack["zeroed_at"]
        assert proc.received[0][:2] == ("estop", 3)
        # unsigned, or signed with another session's secret: refused, never handled
        wrong = bus.send_control(
            session_id=7,
            control_address=address,
            redis_url=dead_redis,
            command="resume",
            secret=bus.new_secret(),
        )
        assert wrong["ok"] is False and len(proc.received) == 1
    finally:
        endpoint.close()


def test_a_scaled_estop_goes_to_the_endpoint_first_and_to_redis_if_it_cannot() -> None:
    """The e-stop's direct way (two process hops fewer); Redis when the endpoint is gone."""
    from tests.conftest import redis_available, require

    require("redis", redis_available(), "nothing listens on 127.0.0.1:6379")
    url = "redis://127.0.0.1:6379/11"  # this test's own keys only, deleted at the end
    secret = bus.new_secret()
    endpoint = bus.SessionEndpoint(9001, url, "127.0.0.1", secret)
    proc = FakeProcess(endpoint)
    address = endpoint.start(proc.on_control)
    try:
        assert address is not None
        sent = dict(session_id=9001, redis_url=url, command="estop", secret=secret, direct=True)
        ack = bus.send_control(control_address=address, **sent)  # type: ignore[arg-type]
        assert ack["ok"] and ack["via"] == "endpoint"
        time.sleep(0.6)  # the control loop is reading the stream
        closed = f"127.0.0.1:{_closed_port()}"
        ack = bus.send_control(control_address=closed, **sent)  # type: ignore[arg-type]
        assert ack["via"] == "redis" and len(proc.received) == 2
    finally:
        endpoint.close()
        import redis

        client = redis.Redis.from_url(url)
        client.delete(*client.keys("rehab:session:9001:*") or ["-"])
        client.close()


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])  # closed again when this returns
