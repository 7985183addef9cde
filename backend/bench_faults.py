"""`rehab bench faults`: how fast a session stops itself when what it depends on goes.

Each figure is the time from the fault (the signal sent, the process killed, Redis
killed) to the moment the session process zeroed every command, which it stamps on
its ``protective_stop`` event. Real processes throughout: `rehab serve` for the
shutdown and the worker's death, and `rehab api` + `rehab worker` on PostgreSQL and a
private `redis-server` for the bus.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx

from backend.bench import ADMIN, PG_URL, _port_open, _session, _wait, machine
from backend.launch import Deployment, free_port, start

LIVE = {"trials": 2, "movement_s": 30.0, "padding_s": 5.0, "rest_s": 0.0}
#: the grace the fail-safe rule promises, ms
GRACE_MS = 250.0


def _patient(c: httpx.Client, code: str) -> int:
    r = c.post("/api/patients", json={"code": code, "affected_side": "left"})
    r.raise_for_status()
    return int(r.json()["id"])


def _live_session(c: httpx.Client, code: str) -> tuple[int, dict[str, Any]]:
    sid = _session(c, _patient(c, code), "live", **LIVE)
    s = _wait(c, sid, lambda x: x["status"] == "running" and x["current_trial"] is not None)
    time.sleep(1.0)  # well into the trial: stimulation is on
    return sid, s


def _stop_at(events: list[dict[str, Any]], cause: str) -> float:
    """Unix time of the protective stop for ``cause`` (the zeroing instant)."""
    for e in events:
        if e["kind"] == "protective_stop" and e["detail"].startswith(cause):
            return datetime.fromisoformat(e["at"]).timestamp()
    raise RuntimeError(f"no protective stop for {cause!r}: {events}")


def _events_from_db(dep: Deployment, sid: int) -> list[dict[str, Any]]:
    import sqlalchemy as sa

    engine = sa.create_engine(
        dep.env.get("REHAB_DATABASE_URL") or f"sqlite:///{dep.data_dir}/rehab.db"
    )
    with engine.connect() as conn:
        rows = conn.execute(
            sa.text("SELECT kind, detail, at FROM session_event WHERE session_id = :s"),
            {"s": sid},
        ).all()
    engine.dispose()
    out = []
    for kind, detail, at in rows:
        stamp = at if isinstance(at, datetime) else datetime.fromisoformat(str(at))
        if stamp.tzinfo is None:
            from datetime import UTC

            stamp = stamp.replace(tzinfo=UTC)
        out.append({"kind": kind, "detail": detail, "at": stamp.isoformat()})
    return out


def _metric(ms: float, target: float) -> dict[str, Any]:
    return {"value": round(ms, 1), "unit": "ms", "target": target}


def shutdown_stop_ms(tmp: Path) -> dict[str, Any]:
    dep = start(tmp / "shutdown", admin=ADMIN, serve=True)
    try:
        sid, _ = _live_session(dep.client(), "BF-TERM")
        sent = time.time()
        dep.api.send_signal(signal.SIGTERM)
        dep.api.wait(60)
    finally:
        dep.stop()
    return _metric(1000.0 * (_stop_at(_events_from_db(dep, sid), "server shutdown") - sent), 25.0)


def worker_death_stop_ms(tmp: Path) -> dict[str, Any]:
    dep = start(tmp / "kill", admin=ADMIN, serve=True)
    try:
        c = dep.client()
        sid, s = _live_session(c, "BF-KILL")
        worker_pid = int(str(s["worker_id"]).rpartition("-")[2])
        sent = time.time()
        os.kill(worker_pid, signal.SIGKILL)
        _wait(c, sid, lambda x: x["status"] == "interrupted", timeout=60)
        at = _stop_at(c.get(f"/api/sessions/{sid}/events").json()["data"], "worker lost")
    finally:
        dep.stop()
    return _metric(1000.0 * (at - sent), GRACE_MS)


def bus_loss_stop_ms(tmp: Path) -> dict[str, Any] | None:
    server = shutil.which("redis-server")
    if server is None or not _port_open(5432):
        print(
            "bench faults: no redis-server or PostgreSQL; bus_loss_stop_ms skipped", file=sys.stderr
        )
        return None
    import sqlalchemy as sa

    port = free_port()
    redis_proc = subprocess.Popen(
        [server, "--port", str(port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no"],
        stdout=subprocess.DEVNULL,
    )
    name = f"rehab_faults_{secrets.token_hex(4)}"
    admin = sa.create_engine(PG_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    dep = None
    try:
        time.sleep(0.5)
        dep = start(
            tmp / "bus",
            admin=ADMIN,
            redis_url=f"redis://127.0.0.1:{port}/0",
            database_url=PG_URL.rsplit("/", 1)[0] + f"/{name}",
        )
        sid, _ = _live_session(dep.client(), "BF-BUS")
        sent = time.time()
        redis_proc.kill()
        redis_proc.wait()
        deadline = time.monotonic() + 30
        at = None
        while at is None and time.monotonic() < deadline:
            time.sleep(0.5)
            try:
                at = _stop_at(_events_from_db(dep, sid), "bus lost")
            except RuntimeError:
                at = None
        if at is None:
            raise RuntimeError("no protective stop after the bus was lost")
        return _metric(1000.0 * (at - sent), GRACE_MS)
    finally:
        if dep is not None:
            dep.stop()
        if redis_proc.poll() is None:
            redis_proc.kill()
        with admin.connect() as conn:
            conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def run_faults(args: argparse.Namespace) -> int:
    metrics: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="rehab-faults-") as tmp:
        root = Path(tmp)
        metrics["shutdown_stop_ms"] = shutdown_stop_ms(root)
        metrics["worker_death_stop_ms"] = worker_death_stop_ms(root)
        if not args.skip_scaled:
            bus = bus_loss_stop_ms(root)
            if bus is not None:
                metrics["bus_loss_stop_ms"] = bus
    print(json.dumps({"benchmark": "faults", "machine": machine(), "metrics": metrics}, indent=2))
    return 0
