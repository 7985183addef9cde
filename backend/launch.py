"""Start a whole deployment from processes (`rehab api` + N `rehab worker`, or `rehab serve`).

Used by the benchmarks and the tests: the same processes as `make run` or
docker-compose, on this machine, against SQLite or PostgreSQL + Redis.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Deployment:
    base_url: str
    data_dir: Path
    env: dict[str, str]
    api: subprocess.Popen[bytes]
    admin: tuple[str, str]
    workers: list[subprocess.Popen[bytes]] = field(default_factory=list)
    #: the control gateway's base address (``rehab serve`` / ``rehab api`` start it)
    control_url: str | None = None

    @property
    def log(self) -> Path:
        return self.data_dir / "api.log"

    def client(self, email: str | None = None, password: str | None = None) -> httpx.Client:
        """An HTTP client logged in with a bearer token (the admin by default)."""
        c = httpx.Client(base_url=self.base_url, timeout=30)
        login = {"email": email or self.admin[0], "password": password or self.admin[1]}
        r = c.post("/api/auth/login", json=login)
        r.raise_for_status()
        c.headers["Authorization"] = f"Bearer {r.json()['access_token']}"
        return c

    def control_client(self, headers: Any = None) -> httpx.Client:
        """An HTTP client of the control gateway, with ``headers`` (a logged-in client's)."""
        if self.control_url is None:
            raise RuntimeError("this deployment runs no control gateway")
        return httpx.Client(base_url=self.control_url, headers=headers, timeout=30)

    def stop(self) -> None:
        procs = [*self.workers, self.api]
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()


def start(
    data_dir: Path,
    *,
    admin: tuple[str, str],
    database_url: str | None = None,
    redis_url: str | None = None,
    workers: int = 1,
    extra_env: dict[str, str] | None = None,
    health_timeout_s: float = 60.0,
    serve: bool = False,
    create_admin: bool = True,
) -> Deployment:
    """Migrate, create the admin account, start the API and the workers, wait for health.

    With ``serve``, one ``rehab serve`` (the API with its worker child) instead; without
    ``create_admin``, a restart on the same ``data_dir`` (the account exists).
    """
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
    gateway = env.get("REHAB_CONTROL_GATEWAY", "true").lower() not in ("0", "false", "no")
    if gateway and "REHAB_CONTROL_PORT" not in env:
        env["REHAB_CONTROL_PORT"] = str(free_port())
    py = [sys.executable, "-m", "backend.cli"]
    subprocess.run([*py, "migrate"], env=env, check=True, cwd=ROOT, capture_output=True)
    if create_admin:
        subprocess.run(
            [*py, "create-user", "--email", admin[0], "--password-stdin", "--role", "admin"],
            env=env,
            check=True,
            cwd=ROOT,
            capture_output=True,
            input=f"{admin[1]}\n".encode(),
        )
    api = subprocess.Popen(
        [*py, "serve" if serve else "api", "--port", str(port)],
        env=env,
        cwd=ROOT,
        stdout=(data_dir / "api.log").open("wb"),
        stderr=subprocess.STDOUT,
    )
    dep = Deployment(f"http://127.0.0.1:{port}", data_dir, env, api, admin)
    if gateway:
        dep.control_url = f"http://127.0.0.1:{env['REHAB_CONTROL_PORT']}"
    for i in range(0 if serve else workers):
        wenv = dict(env, REHAB_WORKER_ID=f"worker-{i}-{port}")
        dep.workers.append(
            subprocess.Popen(
                [*py, "worker"],
                env=wenv,
                cwd=ROOT,
                stdout=(data_dir / f"worker{i}.log").open("wb"),
                stderr=subprocess.STDOUT,
            )
        )
    deadline = time.monotonic() + health_timeout_s
    bases = [dep.base_url, *([dep.control_url] if dep.control_url else [])]
    while time.monotonic() < deadline:
        try:
            if all(httpx.get(f"{b}/api/health", timeout=2).status_code == 200 for b in bases):
                return dep
        except httpx.HTTPError:
            pass
        if api.poll() is not None:
            break
        time.sleep(0.3)
    dep.stop()
    raise RuntimeError(f"API did not become healthy: {dep.log.read_text()[-3000:]}")
