"""`rehab bench`: platform benchmarks, printed as one JSON document.

Everything runs through the real processes (`rehab api` + `rehab worker` + session
processes), first embedded (SQLite, TCP bus), then scaled (PostgreSQL + Redis) when
those servers answer. Figures are ratios or latencies measured in one run.
"""

from __future__ import annotations

import argparse
import contextlib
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


#: the key that marks a Redis database as the benchmark's own (set in an empty one)
CLAIM_KEY = "rehab-bench:claimed"


def claim_redis_db(client: Any) -> Any:
    """Use this database for the scaled benchmark only if it is empty, or holds a former
    benchmark's claim; then it is ours to flush afterwards. Anything else is refused."""
    if client.dbsize() > 0 and client.get(CLAIM_KEY) is None:
        db = client.connection_pool.connection_kwargs.get("db", 0)
        raise SystemExit(
            f"rehab bench: Redis database {db} of REHAB_BENCH_REDIS_URL ({REDIS_URL}) holds "
            "data the benchmark did not write; it will not flush it. Point "
            "REHAB_BENCH_REDIS_URL at an empty database (e.g. redis://127.0.0.1:6379/14)."
        )
    client.set(CLAIM_KEY, "1")
    return client


def release_redis_db(client: Any) -> None:
    """Flush the benchmark's database, if it still carries the benchmark's claim."""
    if client.get(CLAIM_KEY) is not None:
        client.flushdb()
        # keep the claim: a session process still closing may write a key after the
        # flush, and the next run must still know the database as the benchmark's own
        client.set(CLAIM_KEY, "1")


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


def _read_flat_out(
    base_url: str, headers: dict[str, str], sid: int, n: int, stop: Any, count: Any
) -> None:
    """In a process of its own: ``n`` threads reading until ``stop`` is set."""
    import threading

    def run() -> None:
        with httpx.Client(base_url=base_url, headers=headers, timeout=30) as c:
            while not stop.is_set():
                for url in ("/api/patients", f"/api/sessions/{sid}"):
                    c.get(url).raise_for_status()
                with count.get_lock():
                    count.value += 2

    threads = [threading.Thread(target=run, daemon=True) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


class Readers:
    """``n`` clients reading ``GET /api/patients`` and ``GET /api/sessions/{id}`` flat out,
    each on its own connection: the ordinary traffic of a busy clinic's dashboards. They
    run in a process of their own, so the e-stop prober's clock is not held up by them.
    The dashboards share one login (20 logins at once from one address would meet the
    login limits, which is not what is measured here)."""

    def __init__(self, dep: Deployment, sid: int, n: int, headers: Any = None) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._stop = ctx.Event()
        self._count = ctx.Value("q", 0)
        self._proc = ctx.Process(
            target=_read_flat_out,
            args=(dep.base_url, dict(headers or {}), sid, n, self._stop, self._count),
            daemon=True,
        )

    @property
    def reads(self) -> int:
        return int(self._count.value)

    def __enter__(self) -> Readers:
        self._proc.start()
        time.sleep(2.0)  # under way before the first e-stop
        self._at_start = self.reads
        self.started = time.monotonic()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.elapsed = time.monotonic() - self.started
        self.counted = self.reads - self._at_start
        self._stop.set()
        self._proc.join(timeout=15)
        if self._proc.is_alive():
            self._proc.kill()


def estop_latencies(
    c: httpx.Client,
    pid: int,
    n: int,
    dep: Deployment | None = None,
    readers: int = 0,
    via: str = "gateway",
) -> tuple[list[float], list[float], float]:
    """ms from sending the e-stop request to the session process zeroing the commands,
    and (second list) from the session process receiving it to the commands zeroed;
    with ``readers`` concurrent clients reading the API meanwhile (their reads per second
    last). ``via``: ``gateway``, the control gateway (the dashboard's e-stop path) when
    the deployment runs one, else ``api``, the API's own control route."""
    from contextlib import nullcontext

    # long enough that every e-stop, reset and resume lands within it, however slow
    sid = _session(c, pid, "live", trials=10, movement_s=30.0, padding_s=5.0, rest_s=0.0)
    _wait(c, sid, lambda s: s["current_trial"] is not None and s["status"] == "running", 120)
    out: list[float] = []
    inside: list[float] = []
    rng = random.Random(1)
    load = Readers(dep, sid, readers, c.headers) if dep is not None and readers else None
    gateway = dep is not None and dep.control_url is not None and via == "gateway"
    own = dep.control_client(c.headers) if gateway and dep is not None else None
    control = own if own is not None else c
    with load if load is not None else nullcontext(), own if own is not None else nullcontext():
        for _ in range(n):
            time.sleep(0.05 + rng.random() * 0.05)  # land anywhere within a control period
            sent = time.time()
            r = control.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
            r.raise_for_status()
            zeroed = float(r.headers["X-Commands-Zeroed-At"])
            out.append((zeroed - sent) * 1000.0)
            inside.append((zeroed - float(r.headers["X-Command-Received-At"])) * 1000.0)
            for command in ("reset", "resume"):
                r = c.post(f"/api/sessions/{sid}/control", json={"command": command})
                if r.status_code != 200:
                    events = c.get(f"/api/sessions/{sid}/events").json()["data"][-6:]
                    raise RuntimeError(f"{command}: {r.status_code} {r.text}; last events {events}")
    c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})
    reads_per_s = load.counted / load.elapsed if load is not None else 0.0
    return out, inside, reads_per_s


#: the e-stop's latency target, and the bound it must stay within (one control period)
ESTOP_TARGET_MS = 5.0
ESTOP_BOUND_MS = 25.0
LOAD_READERS = 20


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
    # through the control gateway, the dashboard's e-stop path (when the deployment runs one)
    via = "control gateway" if dep.control_url else "api route"
    sent_to_zero, received_to_zero, _ = estop_latencies(c, pid, n_estop, dep=dep)
    lat = np.array(sent_to_zero)
    metrics[f"estop_latency_p50_ms{suffix}"] = {
        "value": round(float(np.percentile(lat, 50)), 2),
        "unit": "ms",
    }
    metrics[f"estop_latency_p99_ms{suffix}"] = {
        "value": round(float(np.percentile(lat, 99)), 2),
        "unit": "ms",
        "via": via,
        "target": ESTOP_TARGET_MS,
        "bound": ESTOP_BOUND_MS,
    }
    # the session process's own part: command received -> every command zeroed
    metrics[f"estop_in_process_p99_ms{suffix}"] = {
        "value": round(float(np.percentile(received_to_zero, 99)), 3),
        "unit": "ms",
    }
    # the same 20 readers of the API; the e-stop through the gateway, then (the fallback
    # when the gateway does not answer) through the API's own route
    routes = [("", "gateway")] if dep.control_url else []
    for key, route in [*routes, ("_api_route" if routes else "", "api")]:
        loaded, _, reads_per_s = estop_latencies(
            c, pid, n_estop, dep=dep, readers=LOAD_READERS, via=route
        )
        metrics[f"estop_latency_p99_ms{suffix}_loaded{key}"] = {
            "value": round(float(np.percentile(loaded, 99)), 2),
            "unit": "ms",
            "p50": round(float(np.percentile(loaded, 50)), 2),
            "via": "control gateway" if route == "gateway" else "api route",
            "readers": LOAD_READERS,
            "reads_per_s_meanwhile": round(reads_per_s, 1),
            "target": ESTOP_TARGET_MS,
            "bound": ESTOP_BOUND_MS,
        }


def live_sessions_capacity(
    tmp: Path, steps: tuple[int, ...] = (1, 2, 4, 6, 8, 10, 12)
) -> dict[str, Any]:
    """The most live exo3d_fes sessions, each with a viewer and a telemetry reader
    attached, whose every trial keeps p99 tick lateness under 10 % of the control period
    with no missed deadline. One worker with as many threads as sessions."""
    import asyncio

    import websockets

    from backend.viewer.router import VISER_SUBPROTOCOL

    per_step: dict[str, Any] = {}
    capacity = 0
    dep = start(tmp, admin=ADMIN, extra_env={"REHAB_WORKER_THREADS": str(max(steps))})
    try:
        c = dep.client()
        pid = int(
            c.post("/api/patients", json={"code": "CAP", "affected_side": "left"}).json()["id"]
        )
        token = c.headers["Authorization"].split(" ", 1)[1]
        ws_base = dep.base_url.replace("http://", "ws://")
        period_ms = 25.0
        received: list[int] = []  # per session of a step: its sockets' fewest messages
        for k in steps:
            sids = [
                _session(c, pid, "live", trials=1, movement_s=8.0, padding_s=1.0) for _ in range(k)
            ]
            for sid in sids:
                _wait(c, sid, lambda s: s["status"] == "running", 120)

            async def watch(sid: int) -> None:
                headers = {"Authorization": f"Bearer {token}"}
                # both attached, or the figure is not what it says: a failure here is raised
                # (the viewer's socket is the API's viser proxy, with viser's subprotocol)
                sockets = [
                    await websockets.connect(
                        f"{ws_base}/api/sessions/{sid}/live", additional_headers=headers
                    ),
                    await websockets.connect(
                        f"{ws_base}/viser/{sid}",
                        additional_headers=headers,
                        subprotocols=[websockets.Subprotocol(VISER_SUBPROTOCOL)],
                        max_size=None,
                    ),
                ]
                counts = [0, 0]

                async def drain(i: int) -> None:
                    # read every message as a browser would (none piles up in the proxy)
                    with contextlib.suppress(websockets.WebSocketException):
                        async for _msg in sockets[i]:
                            counts[i] += 1

                readers = [asyncio.create_task(drain(i)) for i in range(2)]
                try:
                    deadline = time.monotonic() + 60
                    while time.monotonic() < deadline:
                        await asyncio.sleep(0.5)
                        s = await asyncio.to_thread(lambda: c.get(f"/api/sessions/{sid}").json())
                        if not s["active"]:
                            break
                finally:
                    for ws in sockets:
                        await ws.close()
                    await asyncio.gather(*readers)
                received.append(min(counts))

            async def watch_all(ids: list[int]) -> None:
                await asyncio.gather(*(watch(sid) for sid in ids))

            received.clear()
            asyncio.run(watch_all(sids))
            worst_p99 = 0.0
            missed = 0.0
            for sid in sids:
                _wait(c, sid, lambda s: not s["active"], 120)
                for t in c.get(f"/api/sessions/{sid}/trials").json()["data"]:
                    timing = t.get("timing") or {}
                    worst_p99 = max(worst_p99, float(timing.get("lateness_p99_ms", 1e9)))
                    missed += float(timing.get("missed_deadlines", 1e9))
            ok = worst_p99 < 0.1 * period_ms and missed == 0
            per_step[str(k)] = {
                "worst_p99_lateness_ms": round(worst_p99, 3),
                "missed": missed,
                # fewest messages one session's telemetry or viewer socket carried
                "fewest_messages_per_socket": min(received),
            }
            if not ok:
                break
            capacity = k
    finally:
        dep.stop()
    return {
        "value": capacity,
        "unit": "sessions",
        "target": 8,
        "rule": "p99 tick lateness < 10 % of the period, no missed deadline, viewer attached",
        "steps": per_step,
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
    cohort = getattr(args, "cohort", None)
    if cohort is not None:
        from sim.fidelity.cohort import run_cohort

        try:
            doc = run_cohort(args.station, cohort)
        except ValueError as exc:
            print(f"rehab bench fidelity: {exc}", file=sys.stderr)
            return 2
        bench = {"benchmark": f"fidelity.{args.station}.cohort", "machine": machine()}
        print(json.dumps({**bench, **doc}, indent=2))
        return 0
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
    if args.suite == "api":
        from backend.bench_api import run_api

        return run_api(args)
    if args.suite == "population":
        from backend.bench_population import run_population

        return run_population(args)
    if args.suite == "sensitivity":
        from backend.bench_sensitivity import run_sensitivity

        return run_sensitivity(args)
    if args.suite == "study":
        from backend.bench_study import run_study_bench

        return run_study_bench(args)
    from sim.patient import ArmAnthropometrics
    from sim.protocol import Exo3dFesProtocol
    from sim.stations import make_station

    metrics: dict[str, Any] = {}
    period = make_station("exo3d_fes", Exo3dFesProtocol(), ArmAnthropometrics(), 0)
    metrics["control_period_ms"] = {"value": period.control_period_s * 1000.0, "unit": "ms"}
    with tempfile.TemporaryDirectory(prefix="rehab-bench-") as tmp:
        metrics["report_pdf_s"] = report_pdf_metric(Path(tmp))
        if not args.skip_capacity:
            metrics["live_sessions_capacity"] = live_sessions_capacity(Path(tmp) / "capacity")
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
            bench_redis = claim_redis_db(redis.Redis.from_url(REDIS_URL))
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
                release_redis_db(bench_redis)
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
