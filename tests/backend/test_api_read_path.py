"""The API's per-request machinery (issue 20): what every read pays, and only that.

- FastAPI's own OpenTelemetry wrapper is off in the application and in the bench's bare
  endpoint alike (the platform has its own metrics and request log), so a request never
  passes through it, while the platform's request log line and latency histogram stay;
- ``rehab serve`` runs uvicorn on uvloop and the httptools parser (both dependencies).
"""

from __future__ import annotations

import logging
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from backend import db as database
from backend.app import FRAMEWORK_TELEMETRY, create_app
from backend.auth.service import default_site
from backend.reports.synthetic import make_history
from backend.sessions.models import RehabSession
from tests.backend.test_auth import login


def test_framework_telemetry_is_off_in_the_app_and_the_bare_endpoint(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from fastapi.telemetry import _asgi

    assert FRAMEWORK_TELEMETRY == {"tracing": False, "metrics": False, "logs": False}

    async def refuse(self: Any, **_kw: Any) -> None:
        raise AssertionError("a request went through FastAPI's telemetry wrapper")

    monkeypatch.setattr(_asgi.NativeTelemetry, "__call__", refuse)
    from fastapi import FastAPI

    bare = FastAPI(telemetry=FRAMEWORK_TELEMETRY)

    @bare.get("/bare")
    def answer() -> dict[str, int]:
        return {"ok": 1}

    with TestClient(bare) as client:
        assert client.get("/bare").json() == {"ok": 1}
    # the default would wrap it: the test would notice
    wrapped = FastAPI()
    wrapped.get("/bare")(answer)
    if wrapped._native_telemetry.enabled():
        with TestClient(wrapped) as client, pytest.raises(AssertionError, match="telemetry"):
            client.get("/bare")


def test_a_session_read_skips_the_framework_wrapper_but_keeps_the_request_log(
    app_client: TestClient, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    from fastapi.telemetry import _asgi

    async def refuse(self: Any, **_kw: Any) -> None:
        raise AssertionError("a request went through FastAPI's telemetry wrapper")

    monkeypatch.setattr(_asgi.NativeTelemetry, "__call__", refuse)
    with database.get_sessionmaker()() as db:
        patient = make_history(db, site_id=default_site(db=db).id, sessions=1, trials=1)
        sid = db.scalar(select(RehabSession.id).where(RehabSession.patient_id == patient.id))
    h = {"Authorization": f"Bearer {login(app_client)}", "X-Request-Id": "read-path-test-1"}
    with caplog.at_level(logging.INFO, logger="backend.request"):
        r = app_client.get(f"/api/sessions/{sid}", headers=h)
    assert r.status_code == 200 and r.json()["id"] == sid
    assert r.headers["x-request-id"] == "read-path-test-1"  # the platform's middleware ran
    lines = [rec for rec in caplog.records if getattr(rec, "request_id", "") == h["X-Request-Id"]]
    assert len(lines) == 1
    assert getattr(lines[0], "route", None) == "/api/sessions/{session_id}"
    assert getattr(lines[0], "status", None) == 200


def test_uvicorn_picks_uvloop_and_httptools_as_serve_leaves_it_to() -> None:
    """``backend.worker.serving.serve`` keeps uvicorn's ``auto`` loop and parser: with
    both dependencies installed that is uvloop and httptools."""
    import uvicorn
    from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

    config = uvicorn.Config(create_app(start_reaper=False), http="auto", loop="auto")
    config.load()
    assert config.http_protocol_class is HttpToolsProtocol
    factory = config.get_loop_factory()
    assert factory is not None
    loop = factory()
    try:
        import uvloop

        assert isinstance(loop, uvloop.Loop)
    finally:
        loop.close()
