"""`rehab bench`: platform benchmarks, printed as one JSON document.

Everything runs through the real processes (`rehab api` + `rehab worker` + session
processes), first embedded (SQLite, TCP bus), then scaled (PostgreSQL + Redis) when
those servers answer. Figures are ratios or latencies measured in one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import secrets
import socket
import statistics
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from backend.launch import Deployment, start

ADMIN = ("bench@localhost", secrets.token_urlsafe(12))
PG_URL = os.environ.get("REHAB_BENCH_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
REDIS_URL = os.environ.get("REHAB_BENCH_REDIS_URL", "redis://127.0.0.1:6379/14")


def machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def _port_open(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return True
    except OSError:
        return False


def _wait(c: httpx.Client, sid: int, pred: Any, timeout: float = 300) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = c.get(f"/api/sessions/{sid}").json()
        if pred(s):
            return dict(s)
        time.sleep(0.2)
    raise RuntimeError(f"session {sid} timed out: {s}")


def _session(c: httpx.Client, pid: int, pacing: str, **protocol: Any) -> int:
    r = c.post(
        "/api/sessions",
        json={"patient_id": pid, "kind": "exo3d_fes", "pacing": pacing, "protocol": protocol},
    )
    r.raise_for_status()
    return int(r.json()["id"])


def realtime_factor(c: httpx.Client, pid: int, trials: int = 5) -> tuple[float, float]:
    """Simulated seconds per wall second of trials run in batch pacing (mean, sd)."""
    sid = _session(c, pid, "batch", trials=trials)
    _wait(c, sid, lambda s: not s["active"])
    ratios = []
    for t in c.get(f"/api/sessions/{sid}/trials").json()["data"]:
        wall = (
            datetime.fromisoformat(t["ended_at"]) - datetime.fromisoformat(t["started_at"])
        ).total_seconds()
        ratios.append(t["duration_s"] / wall)
    return statistics.fmean(ratios), statistics.stdev(ratios) if len(ratios) > 1 else 0.0


def estop_latencies(c: httpx.Client, pid: int, n: int) -> tuple[list[float], list[float]]:
    """ms from sending the e-stop request to the session process zeroing the commands,
    and (second list) from the session process receiving it to the commands zeroed."""
    sid = _session(c, pid, "live", trials=1, movement_s=30.0, padding_s=5.0)
    _wait(c, sid, lambda s: s["current_trial"] is not None and s["status"] == "running", 120)
    out: list[float] = []
    inside: list[float] = []
    rng = random.Random(1)
    for _ in range(n):
        time.sleep(0.05 + rng.random() * 0.05)  # land anywhere within a control period
        sent = time.time()
        r = c.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
        r.raise_for_status()
        zeroed = float(r.headers["X-Commands-Zeroed-At"])
        out.append((zeroed - sent) * 1000.0)
        inside.append((zeroed - float(r.headers["X-Command-Received-At"])) * 1000.0)
        c.post(f"/api/sessions/{sid}/control", json={"command": "reset"}).raise_for_status()
        c.post(f"/api/sessions/{sid}/control", json={"command": "resume"}).raise_for_status()
    c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})
    return out, inside


def measure(dep: Deployment, n_estop: int, suffix: str, metrics: dict[str, Any]) -> None:
    c = dep.client()
    r = c.post("/api/patients", json={"code": f"BENCH{suffix or '-E'}", "affected_side": "left"})
    r.raise_for_status()
    pid = int(r.json()["id"])
    if not suffix:
        mean, sd = realtime_factor(c, pid)
        metrics["trial_realtime_factor"] = {
            "value": round(mean, 1),
            "unit": "x",
            "sd": round(sd, 1),
        }
    sent_to_zero, received_to_zero = estop_latencies(c, pid, n_estop)
    lat = np.array(sent_to_zero)
    metrics[f"estop_latency_p50_ms{suffix}"] = {
        "value": round(float(np.percentile(lat, 50)), 2),
        "unit": "ms",
    }
    metrics[f"estop_latency_p99_ms{suffix}"] = {
        "value": round(float(np.percentile(lat, 99)), 2),
        "unit": "ms",
    }
    # the session process's own part: command received -> every command zeroed
    metrics[f"estop_in_process_p99_ms{suffix}"] = {
        "value": round(float(np.percentile(received_to_zero, 99)), 3),
        "unit": "ms",
    }


def report_pdf_metric(tmp: Path, sessions: int = 18, trials: int = 30) -> dict[str, Any]:
    """Seconds to build a patient's PDF report (18 sessions x 30 trials), temp SQLite DB.

    ``value`` is the first (cold) run, imports of matplotlib and reportlab included;
    ``sd`` is over that run and two warm ones.
    """
    from sqlalchemy.orm import Session

    from backend.auth.service import default_site
    from backend.cli import migrate
    from backend.db import make_engine
    from backend.reports.synthetic import make_history

    url = f"sqlite:///{tmp / 'report.db'}"
    migrate(url=url)
    engine = make_engine(url)
    times: list[float] = []
    try:
        with Session(engine) as db:
            patient = make_history(
                db, site_id=default_site(db=db).id, sessions=sessions, trials=trials
            )
            for _ in range(3):
                start_t = time.perf_counter()
                from backend.reports import pdf, service

                pdf.build_pdf(service.history(db=db, patient=patient, pseudonymised=False))
                times.append(time.perf_counter() - start_t)
    finally:
        engine.dispose()
    return {"value": round(times[0], 3), "unit": "s", "sd": round(statistics.stdev(times), 3)}


def run_fidelity(args: argparse.Namespace) -> int:
    from sim import fidelity

    if not args.station:
        print(
            f"rehab bench fidelity: give --station (one of: {', '.join(fidelity.STATIONS)})",
            file=sys.stderr,
        )
        return 2
    try:
        metrics = fidelity.run(args.station)
    except ValueError as exc:
        print(f"rehab bench fidelity: {exc}", file=sys.stderr)
        return 2
    print(
        json.dumps(
            {"benchmark": f"fidelity.{args.station}", "machine": machine(), "metrics": metrics},
            indent=2,
        )
    )
    return 0


def run_bench(args: argparse.Namespace) -> int:
    if args.suite == "fidelity":
        return run_fidelity(args)
    if args.suite == "sim":
        from backend.bench_sim import run_sim

        return run_sim(args)
    if args.suite == "faults":
        from backend.bench_faults import run_faults

        return run_faults(args)
    from sim.patient import ArmAnthropometrics
    from sim.protocol import Exo3dFesProtocol
    from sim.stations import make_station

    metrics: dict[str, Any] = {}
    period = make_station("exo3d_fes", Exo3dFesProtocol(), ArmAnthropometrics(), 0)
    metrics["control_period_ms"] = {"value": period.control_period_s * 1000.0, "unit": "ms"}
    with tempfile.TemporaryDirectory(prefix="rehab-bench-") as tmp:
        metrics["report_pdf_s"] = report_pdf_metric(Path(tmp))
        dep = start(Path(tmp) / "embedded", admin=ADMIN)
        try:
            measure(dep, args.estop_samples, "", metrics)
        finally:
            dep.stop()
        if not args.skip_scaled and _port_open(5432) and _port_open(6379):
            import redis
            import sqlalchemy as sa

            name = f"rehab_bench_{secrets.token_hex(4)}"
            admin = sa.create_engine(PG_URL, isolation_level="AUTOCOMMIT")
            with admin.connect() as conn:
                conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
            redis.Redis.from_url(REDIS_URL).flushdb()
            dep = start(
                Path(tmp) / "scaled",
                admin=ADMIN,
                redis_url=REDIS_URL,
                database_url=PG_URL.rsplit("/", 1)[0] + f"/{name}",
            )
            try:
                measure(dep, args.estop_samples, "_scaled", metrics)
            finally:
                dep.stop()
                redis.Redis.from_url(REDIS_URL).flushdb()
                with admin.connect() as conn:
                    conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
                admin.dispose()
        else:
            print(
                "bench: PostgreSQL or Redis not reachable; skipping the _scaled metrics",
                file=sys.stderr,
            )
    print(json.dumps({"benchmark": "platform", "machine": machine(), "metrics": metrics}, indent=2))
    return 0
