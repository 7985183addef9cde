"""Database outages, against real processes and a private PostgreSQL cluster that the
test starts (``initdb``) and stops: the API answers 503 meanwhile; a session outlives
an outage shorter than its lease, stops itself when the outage outlasts the lease, is
then ``interrupted`` with the cause "lease lost", and resumes with every trial once.

The tests assert causes and order, never how fast.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD, Server, require, wait_for

PG_BIN = Path("/usr/lib/postgresql/15/bin")
LEASE_S = 4.0  # what backend.launch.start sets: the guard stops a session 1 s before


def _pg_bin() -> Path | None:
    found = shutil.which("initdb")
    if found:
        return Path(found).parent
    candidates = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"))
    return candidates[-1].parent if candidates else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Cluster:
    """A private PostgreSQL server: its own directory, port and socket."""

    bin: Path
    data: Path
    port: int

    @property
    def url(self) -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"

    def _as_owner(self, *argv: str) -> list[str]:
        # initdb and postgres refuse to run as root
        return ["runuser", "-u", "postgres", "--", *argv] if os.geteuid() == 0 else list(argv)

    def pg_ctl(self, *args: str) -> None:
        subprocess.run(
            self._as_owner(str(self.bin / "pg_ctl"), "-D", str(self.data), "-s", *args),
            check=True,
            capture_output=True,
            timeout=60,
        )

    def start(self) -> None:
        opts = f"-p {self.port} -k {self.data} -c listen_addresses=127.0.0.1 -c fsync=off"
        self.pg_ctl("-o", opts, "-l", str(self.data / "server.log"), "-w", "start")

    def stop(self) -> None:
        self.pg_ctl("-m", "immediate", "-w", "stop")


@pytest.fixture
def cluster() -> Iterator[Cluster]:
    bin_dir = _pg_bin()
    require("postgres", bin_dir is not None, "no initdb (Debian's postgresql package)")
    assert bin_dir is not None
    root = Path(tempfile.mkdtemp(prefix="rehab-pg-"))
    root.chmod(0o755)
    data = root / "data"
    data.mkdir()
    if os.geteuid() == 0:
        shutil.chown(data, "postgres", "postgres")
    c = Cluster(bin_dir, data, _free_port())
    subprocess.run(
        c._as_owner(str(bin_dir / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres"),
        check=True,
        capture_output=True,
        timeout=120,
    )
    c.start()
    try:
        yield c
    finally:
        with contextlib.suppress(subprocess.CalledProcessError):  # already stopped
            c.stop()
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture
def deployment(cluster: Cluster, tmp_path: Path) -> Iterator[Server]:
    from backend.launch import start

    srv = start(tmp_path, admin=(ADMIN_EMAIL, ADMIN_PASSWORD), database_url=cluster.url)
    try:
        yield srv
    finally:
        srv.stop()


def _session(c: httpx.Client, **protocol: Any) -> int:
    r = c.post("/api/patients", json={"code": f"P-{time.monotonic_ns()}", "affected_side": "left"})
    assert r.status_code == 201, r.text
    body = {
        "patient_id": r.json()["id"],
        "kind": "exo3d_fes",
        "pacing": "live",
        "protocol": protocol,
    }
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _get(c: httpx.Client, sid: int) -> dict[str, Any]:
    r = c.get(f"/api/sessions/{sid}")
    r.raise_for_status()
    return dict(r.json())


def _running_trial(c: httpx.Client, sid: int) -> None:
    wait_for(
        lambda: (s := _get(c, sid))["status"] == "running" and s["current_trial"] is not None,
        timeout=120,
        what="the session to run a trial",
    )


def _outage(cluster: Cluster, c: httpx.Client, seconds: float) -> list[httpx.Response]:
    """Stop the database for ``seconds``; what the API answered meanwhile."""
    cluster.stop()
    answers = []
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            answers.append(c.get("/api/patients"))
            time.sleep(0.3)
    finally:
        cluster.start()
    return answers


def _assert_503s(answers: list[httpx.Response]) -> None:
    assert answers
    for r in answers:
        assert r.status_code == 503, r.text
        assert r.headers["content-type"].startswith("application/problem+json")
        assert int(r.headers["retry-after"]) >= 1


def _trial_indices(c: httpx.Client, sid: int) -> list[int]:
    return [int(t["index"]) for t in c.get(f"/api/sessions/{sid}/trials").json()["data"]]


def test_a_short_outage_the_api_answers_503_and_the_session_completes(
    cluster: Cluster, deployment: Server
) -> None:
    c = deployment.client()
    sid = _session(c, trials=2, movement_s=6.0, padding_s=1.0, rest_s=0.5)
    _running_trial(c, sid)
    _assert_503s(_outage(cluster, c, 1.0))  # shorter than the lease's grace
    wait_for(lambda: not _get(c, sid)["active"], timeout=180, what="the session to end")
    s = _get(c, sid)
    assert s["status"] == "completed", s
    assert _trial_indices(c, sid) == [0, 1]
    kinds = [e["kind"] for e in c.get(f"/api/sessions/{sid}/events").json()["data"]]
    assert "protective_stop" not in kinds and "interrupted" not in kinds


def test_a_long_outage_stops_the_session_as_lease_lost_and_it_resumes(
    cluster: Cluster, deployment: Server
) -> None:
    c = deployment.client()
    sid = _session(c, trials=2, movement_s=6.0, padding_s=1.0, rest_s=0.5)
    _running_trial(c, sid)
    answers = _outage(cluster, c, LEASE_S + 3.0)  # longer than the lease
    _assert_503s(answers)
    wait_for(lambda: _get(c, sid)["status"] == "interrupted", timeout=60, what="interrupted")
    s = _get(c, sid)
    assert s["detail"] == "lease lost", s
    done_before = s["trials_done"]
    assert done_before < 2  # the trial under way when the database went was not committed
    assert _trial_indices(c, sid) == list(range(done_before))
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "resume"})
    assert r.status_code == 200, r.text
    wait_for(lambda: not _get(c, sid)["active"], timeout=180, what="the resumed session")
    assert _get(c, sid)["status"] == "completed"
    assert _trial_indices(c, sid) == [0, 1]  # every trial exactly once
