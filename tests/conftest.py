"""Shared fixtures: databases (SQLite and PostgreSQL), the in-process app, a real server.

Tests that need a service (PostgreSQL, Redis, Chromium) skip with a clear message
when it is missing, except with ``REHAB_TEST_REQUIRE=all`` (set by ``.ci/run``),
where they fail instead.
"""

from __future__ import annotations

import os
import secrets
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from backend.launch import Deployment, start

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
    from backend.auth import cache as token_cache
    from backend.sessions import estop

    token_cache.cache.clear()
    estop.reset()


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


Server = Deployment


def start_server(
    data_dir: Path,
    *,
    database_url: str | None = None,
    redis_url: str | None = None,
    workers: int = 1,
    extra_env: dict[str, str] | None = None,
) -> Deployment:
    """`rehab api` + `workers` x `rehab worker` with the test admin account."""
    return start(
        data_dir,
        admin=(ADMIN_EMAIL, ADMIN_PASSWORD),
        database_url=database_url,
        redis_url=redis_url,
        workers=workers,
        extra_env=extra_env,
    )


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A real embedded-mode deployment: `rehab api` + one `rehab worker`, SQLite."""
    srv = start_server(tmp_path_factory.mktemp("server"))
    try:
        yield srv
    finally:
        srv.stop()


def wait_for(fn, timeout: float = 120.0, interval: float = 0.3, what: str = "condition"):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = fn()
        if last:
            return last
        time.sleep(interval)
    raise AssertionError(f"timed out waiting for {what}; last value {last!r}")
