"""Scaled mode with a private ``redis-server`` that the test kills and starts again.

A live session whose bus goes stops itself (a protective stop, cause "bus lost"); when
Redis is back, ``reset`` then ``resume`` continue it, and a session that was queued
before the outage (a Redis without persistence forgets its queue) still runs: the
reaper enqueues it again from the database. Causes and order, never how fast.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD, Server, require, wait_for


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PrivateRedis:
    def __init__(self, binary: str, port: int) -> None:
        self.binary, self.port = binary, port
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [
                self.binary,
                "--port",
                str(self.port),
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "no",
            ],
            stdout=subprocess.DEVNULL,
        )
        wait_for(lambda: self._answers(), timeout=20, what="redis-server to listen")

    def _answers(self) -> bool:
        try:
            with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                return True
        except OSError:
            return False

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def redis_server() -> Iterator[PrivateRedis]:
    binary = shutil.which("redis-server")
    require("redis", binary is not None, "no redis-server binary")
    assert binary is not None
    server = PrivateRedis(binary, _free_port())
    server.start()
    try:
        yield server
    finally:
        server.kill()


@pytest.fixture
def scaled(redis_server: PrivateRedis, pg_database: str, tmp_path: Path) -> Iterator[Server]:
    from backend.launch import start

    srv = start(
        tmp_path,
        admin=(ADMIN_EMAIL, ADMIN_PASSWORD),
        redis_url=redis_server.url,
        database_url=pg_database,
        extra_env={"REHAB_WORKER_THREADS": "1"},  # a second session waits in the queue
    )
    try:
        yield srv
    finally:
        srv.stop()


def _session(c: httpx.Client, pid: int, **protocol: Any) -> int:
    body = {"patient_id": pid, "kind": "exo3d_fes", "pacing": "live", "protocol": protocol}
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _get(c: httpx.Client, sid: int) -> dict[str, Any]:
    r = c.get(f"/api/sessions/{sid}")
    r.raise_for_status()
    return dict(r.json())


def test_after_a_redis_outage_reset_and_resume_continue_and_the_queued_session_runs(
    redis_server: PrivateRedis, scaled: Server
) -> None:
    c = scaled.client()
    pid = int(c.post("/api/patients", json={"code": "BUS-1", "affected_side": "left"}).json()["id"])
    live = _session(c, pid, trials=2, movement_s=8.0, padding_s=1.0, rest_s=0.5)
    wait_for(
        lambda: (s := _get(c, live))["status"] == "running" and s["current_trial"] is not None,
        timeout=120,
        what="the live session to run a trial",
    )
    queued = _session(c, pid, trials=1, movement_s=4.0, padding_s=1.0, rest_s=0.0)
    assert _get(c, queued)["status"] == "queued"  # the one worker thread is taken

    redis_server.kill()  # the queue and the bus are gone, with what Redis held
    wait_for(lambda: _get(c, live)["status"] == "estopped", timeout=30, what="protective stop")
    events = c.get(f"/api/sessions/{live}/events").json()["data"]
    assert any(e["kind"] == "protective_stop" and "bus lost" in e["detail"] for e in events)
    done_at_stop = _get(c, live)["trials_done"]

    redis_server.start()  # an empty Redis: the queued session's task is lost
    time.sleep(1.5)  # the session's control loop reconnects
    for command in ("reset", "resume"):
        r = c.post(f"/api/sessions/{live}/control", json={"command": command})
        assert r.status_code == 200, (command, r.text)
    wait_for(lambda: not _get(c, live)["active"], timeout=180, what="the live session to end")
    assert _get(c, live)["status"] == "completed"
    trials = c.get(f"/api/sessions/{live}/trials").json()["data"]
    assert [t["index"] for t in trials] == [0, 1]  # each exactly once
    assert done_at_stop <= 2

    # the reaper finds it queued in the database and absent from the queue
    wait_for(lambda: not _get(c, queued)["active"], timeout=180, what="the queued session")
    assert _get(c, queued)["status"] == "completed"
    assert [t["index"] for t in c.get(f"/api/sessions/{queued}/trials").json()["data"]] == [0]
