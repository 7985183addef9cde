"""Scale-out mode from processes: the API and two workers on PostgreSQL + Redis
(RedisHuey queue, Redis Streams bus), two sessions at once, both completing."""

from __future__ import annotations

import json
import random
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis
from websockets.sync.client import connect

from tests.backend.test_worker import (
    create_patient,
    kill_session_process_then_resume,
    session,
    start_session,
)
from tests.conftest import (
    REDIS_URL,
    Server,
    redis_available,
    require,
    start_server,
    wait_for,
)


@pytest.fixture(scope="module")
def scaled(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    require("redis", redis_available(), "nothing listens on 127.0.0.1:6379")
    from tests.conftest import PG_ADMIN_URL, postgres_available

    require("postgres", postgres_available(), "nothing listens on 127.0.0.1:5432")
    import secrets

    import sqlalchemy as sa

    name = f"rehab_scaled_{secrets.token_hex(4)}"
    admin = sa.create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    db_url = PG_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
    redis_url = REDIS_URL.rsplit("/", 1)[0] + f"/{random.randint(1, 15)}"
    redis.Redis.from_url(redis_url).flushdb()
    srv = start_server(
        Path(tmp_path_factory.mktemp("scaled")),
        database_url=db_url,
        redis_url=redis_url,
        workers=2,
        extra_env={"REHAB_WORKER_THREADS": "1"},
    )
    try:
        yield srv
    finally:
        srv.stop()
        redis.Redis.from_url(redis_url).flushdb()
        with admin.connect() as conn:
            conn.execute(
                sa.text(
                    "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = :n"
                ),
                {"n": name},
            )
            conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}"'))
        admin.dispose()


def test_two_sessions_at_once_on_two_workers_both_complete(scaled: Server) -> None:
    c = scaled.client()
    pid = create_patient(c, "S-TWO")
    a = start_session(c, pid, "batch", trials=3)
    b = start_session(c, pid, "batch", trials=3, task="side")
    both = wait_for(
        lambda: (
            all(not session(c, s)["active"] for s in (a, b)) and [session(c, s) for s in (a, b)]
        ),
        timeout=240,
        what="both sessions finished",
    )
    assert [s["status"] for s in both] == ["completed", "completed"], both
    assert both[0]["worker_id"] != both[1]["worker_id"]  # one session per worker thread
    for s in (a, b):
        trials = c.get(f"/api/sessions/{s}/trials").json()
        assert trials["count"] == 3
        assert trials["data"][-1]["rms_error"] < trials["data"][0]["rms_error"]


def test_live_telemetry_and_estop_over_redis(scaled: Server) -> None:
    c = scaled.client()
    sid = start_session(c, create_patient(c, "S-LIVE"), "live", trials=1, movement_s=20.0)
    wait_for(lambda: session(c, sid)["current_trial"] is not None, timeout=60, what="running")
    token = c.headers["Authorization"].split()[1]
    ws_url = scaled.base_url.replace("http", "ws") + f"/api/sessions/{sid}/live"
    frames = []
    with connect(
        ws_url, additional_headers={"Authorization": f"Bearer {token}"}, open_timeout=10
    ) as ws:
        while len(frames) < 10:
            msg = json.loads(ws.recv(timeout=10))
            if msg["type"] == "frame":
                frames.append(msg)
    assert len({f["t"] for f in frames}) > 5  # time moves
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
    assert r.status_code == 200 and r.json()["status"] == "estopped", r.text
    assert (
        c.post(f"/api/sessions/{sid}/control", json={"command": "stop"}).json()["status"]
        == "stopped"
    )


def test_estop_through_the_control_gateway_and_a_logout_reaches_it_over_redis(
    scaled: Server,
) -> None:
    c = scaled.client()
    sid = start_session(c, create_patient(c, "S-GW"), "live", trials=1, movement_s=20.0)
    wait_for(lambda: session(c, sid)["current_trial"] is not None, timeout=60, what="running")
    with scaled.control_client(c.headers) as g:
        r = g.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
        assert r.status_code == 200 and r.json()["status"] == "estopped", r.text
        assert r.json()["ack"]["zeroed_at"] is not None
        # the gateway caches the token (scaled: revocations come over Redis) ...
        assert g.post(f"/api/sessions/{sid}/control", json={"command": "stop"}).status_code == 200
        assert c.post("/api/auth/logout").status_code == 204
        # ... and the logout on the API reaches it: well within the cache's 10 s TTL, so
        # by the revocation message, not by the entry ageing out
        wait_for(
            lambda: (
                g.post("/api/sessions/999999/control", json={"command": "estop"}).status_code == 401
            ),
            timeout=5,
            what="the revocation at the gateway",
        )


def test_killed_session_process_on_postgres_is_interrupted_and_resumes(scaled: Server) -> None:
    kill_session_process_then_resume(scaled, scaled.env["REHAB_DATABASE_URL"], "S-KILL")
