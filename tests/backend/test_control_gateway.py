"""The control gateway (``rehab control-gateway``): session control in a process of its
own. Against real processes: it e-stops with the read-back and the audit row, refuses
what the API refuses, admits only the dashboard's origin, sees a logout at once, and
``rehab serve`` supervises it (restarted when killed, gone after a signal).

Its latency under load is a bench figure (``rehab bench``), not asserted here."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

import httpx
import pytest

from backend.config import Settings
from backend.sessions.gateway import allowed_origins
from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD, Server, wait_for

LIVE = {"trials": 3, "movement_s": 30.0, "padding_s": 5.0, "rest_s": 0.0}


def _live_session(c: httpx.Client, code: str) -> int:
    r = c.post("/api/patients", json={"code": code, "affected_side": "left"})
    assert r.status_code == 201, r.text
    body = {"patient_id": r.json()["id"], "kind": "exo3d_fes", "pacing": "live", "protocol": LIVE}
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    sid = int(r.json()["id"])
    wait_for(
        lambda: (
            (s := c.get(f"/api/sessions/{sid}").json())["status"] == "running"
            and s["current_trial"] is not None
        ),
        what="the session running",
    )
    return sid


def _gateway(server: Server, headers: Any = None) -> httpx.Client:
    return server.control_client(headers)


def test_the_api_says_where_the_gateway_is(server: Server) -> None:
    assert httpx.get(f"{server.base_url}/api/control-gateway").status_code == 401
    r = server.client().get("/api/control-gateway")
    assert r.status_code == 200
    assert r.json() == {"url": server.control_url}
    health = httpx.get(f"{server.control_url}/api/health").json()
    assert health["process"] == "control-gateway"


def test_an_estop_through_the_gateway_reads_back_zero_and_is_audited_with_its_user(
    server: Server,
) -> None:
    c = server.client()
    sid = _live_session(c, "GW-ESTOP")
    with _gateway(server, c.headers) as g:
        r = g.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
    assert r.status_code == 200, r.text
    ack = r.json()["ack"]
    assert r.json()["status"] == "estopped"
    assert ack["commands"] and all(v == 0.0 for v in ack["commands"].values())
    assert ack["zeroed_at"] is not None and ack["audit"] == "written"
    assert float(r.headers["X-Commands-Zeroed-At"]) == ack["zeroed_at"]
    audit = c.get("/api/audit", params={"object_type": "session", "object_id": sid}).json()
    rows = [a for a in audit["data"] if a["action"] == "session_control"]
    assert rows and rows[-1]["new"]["command"] == "estop"
    assert rows[-1]["user_email"] == ADMIN_EMAIL
    assert c.get(f"/api/sessions/{sid}").json()["status"] == "estopped"
    c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})


def test_the_gateway_refuses_what_the_api_refuses(server: Server) -> None:
    c = server.client()
    with _gateway(server) as anonymous:
        r = anonymous.post("/api/sessions/1/control", json={"command": "estop"})
        assert r.status_code == 401
        r = anonymous.post(
            "/api/sessions/1/control",
            json={"command": "estop"},
            headers={"Authorization": "Bearer not-a-token"},
        )
        assert r.status_code == 401
    # a cookie caller without the CSRF header
    token = c.headers["Authorization"].split()[1]
    with httpx.Client(base_url=str(server.control_url), cookies={"rehab_session": token}) as g:
        r = g.post("/api/sessions/1/control", json={"command": "estop"})
        assert r.status_code == 403, r.text
        assert "X-CSRF-Token" in r.json()["detail"]
    with _gateway(server, c.headers) as g:
        assert g.post("/api/sessions/999999/control", json={"command": "estop"}).status_code == 404
        r = g.post("/api/sessions/1/control", json={"command": "fly"})
        assert r.status_code == 422


def test_cors_admits_the_dashboard_origin_only(server: Server) -> None:
    preflight = {
        "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "content-type,x-csrf-token",
    }
    with _gateway(server) as g:
        ok = g.options("/api/sessions/1/control", headers={"Origin": server.base_url, **preflight})
        assert ok.status_code == 200
        assert ok.headers["access-control-allow-origin"] == server.base_url
        assert ok.headers["access-control-allow-credentials"] == "true"
        evil = g.options(
            "/api/sessions/1/control", headers={"Origin": "http://evil.example", **preflight}
        )
        assert evil.status_code == 400
        assert "access-control-allow-origin" not in evil.headers


def test_a_logout_on_the_api_is_in_force_at_the_gateway_at_once(server: Server) -> None:
    other = server.client()  # a second login of the admin
    with _gateway(server, other.headers) as g:
        # the token works there (the answer is about the session, not the login), and
        # the gateway now holds it in its cache
        for _ in range(2):
            r = g.post("/api/sessions/999999/control", json={"command": "estop"})
            assert r.status_code == 404
        assert other.post("/api/auth/logout").status_code == 204
        # the API's revocation datagram reaches it: well within the cache's 10 s TTL, so
        # by the message, not by the entry ageing out
        wait_for(
            lambda: (
                g.post("/api/sessions/999999/control", json={"command": "estop"}).status_code == 401
            ),
            timeout=5,
            what="the revocation at the gateway",
        )


def test_revocation_datagrams_are_signed() -> None:
    from backend.auth import cache as token_cache

    signed = token_cache._signed("token:abc", "key-1")
    assert token_cache._verified(signed, "key-1") == "token:abc"
    assert token_cache._verified(signed, "key-2") is None
    assert token_cache._verified(b"0" * 64 + b" token:abc", "key-1") is None


def test_allowed_origins_default_to_the_api_address_and_follow_the_setting() -> None:
    default = allowed_origins(Settings(port=8123, host="127.0.0.1"))
    assert "http://127.0.0.1:8123" in default and "http://localhost:8123" in default
    assert all(o.endswith(":8123") for o in default)
    assert allowed_origins(Settings(control_origins="https://clinic.example/, http://x:1")) == [
        "https://clinic.example",
        "http://x:1",
    ]


def _gateway_pid(url: str) -> int | None:
    try:
        return int(httpx.get(f"{url}/api/health", timeout=2).json()["pid"])
    except httpx.HTTPError:
        return None


def test_serve_restarts_a_killed_gateway_and_a_signal_leaves_none(tmp_path: Path) -> None:
    from backend.launch import start

    srv = start(tmp_path, admin=(ADMIN_EMAIL, ADMIN_PASSWORD), serve=True)
    try:
        assert srv.control_url is not None
        first = _gateway_pid(srv.control_url)
        assert first is not None
        os.kill(first, signal.SIGKILL)
        second = wait_for(
            lambda: (p := _gateway_pid(str(srv.control_url))) not in (None, first) and p,
            timeout=60,
            what="a new gateway",
        )
        srv.api.send_signal(signal.SIGTERM)
        srv.api.wait(60)
    finally:
        srv.stop()
    with pytest.raises(ProcessLookupError):
        os.kill(int(second), 0)
    assert _gateway_pid(str(srv.control_url)) is None


def _discovery(monkeypatch: pytest.MonkeyPatch, url: str, **settings: Any) -> str | None:
    from starlette.requests import Request

    from backend.sessions import gateway

    monkeypatch.setattr(gateway, "get_settings", lambda: Settings(**settings))
    host = url.split("://", 1)[1].split("/", 1)[0]
    scope = {
        "type": "http",
        "method": "GET",
        "scheme": url.split("://", 1)[0],
        "path": "/api/control-gateway",
        "query_string": b"",
        "headers": [(b"host", host.encode())],
        "server": (host.rsplit(":", 1)[0], 80),
    }
    return gateway.gateway_address(Request(scope)).url


def test_the_discovery_follows_the_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = "http://clinic.local:8000/api/control-gateway"
    assert _discovery(monkeypatch, seen, port=8000) == "http://clinic.local:8001"
    assert _discovery(monkeypatch, seen, port=8000, control_port=9100) == (
        "http://clinic.local:9100"
    )
    assert _discovery(monkeypatch, seen, control_gateway=False) is None
    assert _discovery(monkeypatch, seen, control_public_url="https://clinic.example/control/") == (
        "https://clinic.example/control"
    )
