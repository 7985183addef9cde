"""Shared fixtures: databases (SQLite and PostgreSQL), the in-process app, a real server.

Tests that need a service (PostgreSQL, Redis, Chromium) skip with a clear message
when it is missing, except with ``REHAB_TEST_REQUIRE=all`` (set by ``.ci/run``),
where they fail instead.
"""

from __future__ import annotations

import os
import secrets
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parent.parent
PG_ADMIN_URL = os.environ.get(
    "REHAB_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
REDIS_URL = os.environ.get("REHAB_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")
ADMIN_EMAIL = "admin@example.org"
ADMIN_PASSWORD = "admin-password-123"


def require(service: str, available: bool, why: str) -> None:
    """Skip (or fail under REHAB_TEST_REQUIRE=all) when a service is missing."""
    if available:
        return
    required = os.environ.get("REHAB_TEST_REQUIRE", "")
    if required == "all" or service in required.split(","):
        pytest.fail(f"{service} is required (REHAB_TEST_REQUIRE={required}) but {why}")
    pytest.skip(f"{service} not available: {why}")


def _port_open(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=1):
            return True
    except OSError:
        return False


def postgres_available() -> bool:
    return _port_open("127.0.0.1", 5432)


def redis_available() -> bool:
    return _port_open("127.0.0.1", 6379)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def pg_database() -> Iterator[str]:
    """A fresh, empty PostgreSQL database; dropped afterwards."""
    require("postgres", postgres_available(), "nothing listens on 127.0.0.1:5432")
    import sqlalchemy as sa

    name = f"rehab_test_{secrets.token_hex(4)}"
    admin = sa.create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    try:
        yield PG_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
    finally:
        with admin.connect() as conn:
            conn.execute(
                sa.text(
                    "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = :n"
                ),
                {"n": name},
            )
            conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}"'))
        admin.dispose()


@pytest.fixture(params=["sqlite", "postgres"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'rehab.db'}"
    return str(request.getfixturevalue("pg_database"))


def configure(monkeypatch: pytest.MonkeyPatch, data_dir: Path, database_url: str) -> None:
    """Point the application's settings at a test database and reset its caches."""
    from backend import config, db

    monkeypatch.setenv("REHAB_DATA_DIR", str(data_dir))
    monkeypatch.setenv("REHAB_DATABASE_URL", database_url)
    monkeypatch.setenv("REHAB_ENV", "test")
    for fn in (config.get_settings, db.get_engine, db.get_sessionmaker):
        fn.cache_clear()


@pytest.fixture
def app_client(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, database_url: str
) -> Iterator[object]:
    """An in-process TestClient on a migrated database with an admin account."""
    from fastapi.testclient import TestClient

    from backend import config, db
    from backend.app import create_app
    from backend.auth.service import create_user
    from backend.cli import migrate

    configure(monkeypatch, tmp_path, database_url)
    migrate()
    with db.get_sessionmaker()() as s:
        create_user(db=s, email=ADMIN_EMAIL, password=ADMIN_PASSWORD, role="admin")
    with TestClient(create_app(start_reaper=False)) as client:
        yield client
    db.get_engine().dispose()
    for fn in (config.get_settings, db.get_engine, db.get_sessionmaker):
        fn.cache_clear()


@dataclass
class Server:
    base_url: str
    data_dir: Path
    env: dict[str, str]
    proc: subprocess.Popen[bytes]
    log: Path

    def client(self, email: str = ADMIN_EMAIL, password: str = ADMIN_PASSWORD) -> httpx.Client:
        c = httpx.Client(base_url=self.base_url, timeout=30)
        r = c.post("/api/auth/login", json={"email": email, "password": password})
        r.raise_for_status()
        c.headers["Authorization"] = f"Bearer {r.json()['access_token']}"
        return c


def start_server(
    data_dir: Path,
    *,
    database_url: str | None = None,
    redis_url: str | None = None,
    workers: int = 1,
    extra_env: dict[str, str] | None = None,
) -> tuple[Server, list[subprocess.Popen[bytes]]]:
    """Start `rehab api` and `workers` separate `rehab worker` processes; wait for health."""
    data_dir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("REHAB_")}
    env.update(
        {
            "REHAB_DATA_DIR": str(data_dir),
            "REHAB_ENV": "test",
            "REHAB_LEASE_S": "4",
            "PYTHONUNBUFFERED": "1",
        }
    )
    if database_url:
        env["REHAB_DATABASE_URL"] = database_url
    if redis_url:
        env["REHAB_REDIS_URL"] = redis_url
    env.update(extra_env or {})
    py = [sys.executable, "-m", "backend.cli"]
    subprocess.run([*py, "migrate"], env=env, check=True, cwd=ROOT, capture_output=True)
    subprocess.run(
        [
            *py,
            "create-user",
            "--email",
            ADMIN_EMAIL,
            "--password",
            ADMIN_PASSWORD,
            "--role",
            "admin",
        ],
        env=env,
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    log = data_dir / "api.log"
    api = subprocess.Popen(
        [*py, "api", "--port", str(port)],
        env=env,
        cwd=ROOT,
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
    )
    procs = []
    for i in range(workers):
        wenv = dict(env, REHAB_WORKER_ID=f"test-worker-{i}")
        procs.append(
            subprocess.Popen(
                [*py, "worker"],
                env=wenv,
                cwd=ROOT,
                stdout=(data_dir / f"worker{i}.log").open("wb"),
                stderr=subprocess.STDOUT,
            )
        )
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{base}/api/health", timeout=2).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if api.poll() is not None:
            raise RuntimeError(f"API exited: {log.read_text()[-3000:]}")
        time.sleep(0.3)
    else:
        raise RuntimeError(f"API did not become healthy: {log.read_text()[-3000:]}")
    return Server(base, data_dir, env, api, log), procs


def stop_processes(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A real embedded-mode deployment: `rehab api` + one `rehab worker`, SQLite."""
    srv, workers = start_server(tmp_path_factory.mktemp("server"))
    try:
        yield srv
    finally:
        stop_processes([*workers, srv.proc])


def wait_for(fn, timeout: float = 120.0, interval: float = 0.3, what: str = "condition"):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = fn()
        if last:
            return last
        time.sleep(interval)
    raise AssertionError(f"timed out waiting for {what}; last value {last!r}")
