"""`rehab bench api`: how many authenticated reads the API serves, and how fast.

Real processes (`rehab api` + `rehab worker`, PostgreSQL + Redis when they answer,
else SQLite) with one live exo3d_fes session running. Fifty clients read
``GET /api/sessions/{id}`` (bearer token) flat out, each on its own keep-alive
connection: 49 of them from two reader processes, and one prober in a process of its
own whose latencies give the percentiles (so the measuring client is not held up by
the others' event loop). The same fifty clients then read a bare FastAPI endpoint that
serves the same JSON from memory, run by the same ``serve`` (same uvicorn settings,
same logging): the ratio of the two throughputs is what the platform's read path
(middleware, login, access check, database, serialisation) costs. The rounds
alternate, API then bare, twice, so a change in the shared machine's load falls on both.
When the live session stops itself meanwhile, ``stops_during`` says in which phase
(the sequential reads, an API round, a bare round, or the start-up before one).

Also: ``python -m backend.bench_api --port P --payload FILE`` runs that bare server.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from backend.bench import (
    ADMIN,
    PG_URL,
    REDIS_URL,
    _port_open,
    _session,
    _wait,
    claim_redis_db,
    machine,
    release_redis_db,
)
from backend.launch import ROOT, Deployment, free_port, start

CLIENTS = 50
READER_PROCESSES = 2
ROUND_S = 5.0
ROUNDS = 2
WARMUP_S = 1.0
SEQUENTIAL_READS = 300
#: the live session: long enough to outlast every round
LIVE = {"trials": 4, "movement_s": 30.0, "padding_s": 5.0, "rest_s": 0.0}
P99_TARGET_MS = 50.0
READS_TARGET = 1000.0
RATIO_TARGET = 0.5


# --- a minimal HTTP/1.1 keep-alive client: cheap per request, so the clients' own CPU
# --- (on the same two cores) takes as little as it can from the servers measured


def _request(host: str, port: int, path: str, headers: dict[str, str]) -> bytes:
    lines = [f"GET {path} HTTP/1.1", f"Host: {host}:{port}"]
    lines += [f"{k}: {v}" for k, v in headers.items()]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def _parse_head(head: bytes) -> tuple[int, int]:
    """Status and Content-Length of a response head (without the blank line)."""
    status_line, _, rest = head.partition(b"\r\n")
    status = int(status_line.split(b" ", 2)[1])
    for line in rest.split(b"\r\n"):
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            return status, int(value)
    raise RuntimeError(f"response without Content-Length: {head[:200]!r}")


async def _client(
    host: str, port: int, request: bytes, start_at: float, end_at: float, out: dict[str, Any]
) -> None:
    reader, writer = await asyncio.open_connection(host, port)
    try:
        while True:
            sent = time.time()
            if sent >= end_at:
                return
            t0 = time.perf_counter()
            writer.write(request)
            head = await reader.readuntil(b"\r\n\r\n")
            status, length = _parse_head(head[:-4])
            await reader.readexactly(length)
            took = time.perf_counter() - t0
            if status != 200:
                out["errors"] += 1
            elif sent >= start_at and sent + took <= end_at:
                out["latencies"].append(took)
    finally:
        writer.close()


def _readers(
    host: str, port: int, request: bytes, n: int, start_at: float, end_at: float, queue: Any
) -> None:
    """In a process of its own: ``n`` clients on one event loop until ``end_at``."""
    out: dict[str, Any] = {"latencies": [], "errors": 0, "prober": False}

    async def main() -> None:
        await asyncio.gather(
            *(_client(host, port, request, start_at, end_at, out) for _ in range(n))
        )

    asyncio.run(main())
    queue.put(out)


def _recv_response(sock: socket.socket, buf: bytearray) -> int:
    """Read one response from ``sock`` (``buf`` keeps what follows it); its status."""
    while (end := buf.find(b"\r\n\r\n")) < 0:
        chunk = sock.recv(65536)
        if not chunk:
            raise RuntimeError("connection closed")
        buf += chunk
    status, length = _parse_head(bytes(buf[:end]))
    total = end + 4 + length
    while len(buf) < total:
        chunk = sock.recv(65536)
        if not chunk:
            raise RuntimeError("connection closed")
        buf += chunk
    del buf[:total]
    return status


def _prober(
    host: str, port: int, request: bytes, start_at: float, end_at: float, queue: Any
) -> None:
    """In a process of its own: one client, one request at a time, each one timed."""
    out: dict[str, Any] = {"latencies": [], "errors": 0, "prober": True}
    buf = bytearray()
    with socket.create_connection((host, port)) as sock:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        while (sent := time.time()) < end_at:
            t0 = time.perf_counter()
            sock.sendall(request)
            status = _recv_response(sock, buf)
            took = time.perf_counter() - t0
            if status != 200:
                out["errors"] += 1
            elif sent >= start_at and sent + took <= end_at:
                out["latencies"].append(took)
    queue.put(out)


def sequential(base_url: str, path: str, headers: dict[str, str], n: int) -> list[float]:
    """ms of ``n`` reads one after another, nothing else reading."""
    host, port = _host_port(base_url)
    request = _request(host, port, path, headers)
    out: list[float] = []
    buf = bytearray()
    with socket.create_connection((host, port)) as sock:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for _ in range(n):
            t0 = time.perf_counter()
            sock.sendall(request)
            if _recv_response(sock, buf) != 200:
                raise RuntimeError(f"GET {path} did not answer 200")
            out.append((time.perf_counter() - t0) * 1000.0)
    return out


def _host_port(base_url: str) -> tuple[str, int]:
    host, _, port = base_url.removeprefix("http://").partition(":")
    return host, int(port)


def load_round(base_url: str, path: str, headers: dict[str, str]) -> dict[str, Any]:
    """One round of CLIENTS clients reading ``path`` flat out for ROUND_S seconds."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    host, port = _host_port(base_url)
    request = _request(host, port, path, headers)
    # the processes start (imports included) before the clock: the window opens later
    start_at = time.time() + 3.0 + WARMUP_S
    end_at = start_at + ROUND_S
    loaders = CLIENTS - 1
    per = [loaders // READER_PROCESSES + (i < loaders % READER_PROCESSES) for i in range(2)]
    procs = [
        ctx.Process(target=_readers, args=(host, port, request, k, start_at, end_at, queue))
        for k in per
    ]
    procs.append(ctx.Process(target=_prober, args=(host, port, request, start_at, end_at, queue)))
    for p in procs:
        p.start()
    results = [queue.get(timeout=ROUND_S + 120) for _ in procs]
    for p in procs:
        p.join(timeout=30)
    (probe,) = [r for r in results if r["prober"]]
    latencies = [t for r in results for t in r["latencies"]]
    return {
        "reads": len(latencies),
        "errors": sum(int(r["errors"]) for r in results),
        "seconds": ROUND_S,
        "probe_ms": [t * 1000.0 for t in probe["latencies"]],
        "all_ms": [t * 1000.0 for t in latencies],
        "window": (start_at, end_at),
    }


def _epoch(iso: str) -> float:
    at = datetime.fromisoformat(iso)
    return (at if at.tzinfo else at.replace(tzinfo=UTC)).timestamp()


def phase_of(at: float, phases: list[tuple[str, float, float]]) -> str:
    """Which phase of the run (``(name, start, end)``, epoch s) the moment ``at`` fell in:
    a round's window, else the gap before the next one (its clients starting up)."""
    for name, begin, end in phases:
        if begin <= at <= end:
            return name
    for name, begin, _ in phases:
        if at < begin:
            return f"before {name}"
    return "after the reads"


def _bare_server(env: dict[str, str], payload: bytes, data_dir: Path) -> tuple[Any, str]:
    path = data_dir / "bare-payload.json"
    path.write_bytes(payload)
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "backend.bench_api", "--port", str(port), "--payload", str(path)],
        env=env,
        cwd=ROOT,
        stdout=(data_dir / "bare.log").open("wb"),
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/bare", timeout=2).content == payload:
                return proc, url
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            break
        time.sleep(0.3)
    proc.kill()
    raise RuntimeError(f"bare server did not start: {(data_dir / 'bare.log').read_text()[-2000:]}")


def _pct(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 2) if values else float("nan")


def measure(dep: Deployment, data_dir: Path) -> dict[str, Any]:
    c = dep.client()
    r = c.post("/api/patients", json={"code": "BENCH-API", "affected_side": "left"})
    r.raise_for_status()
    sid = _session(c, int(r.json()["id"]), "live", **LIVE)
    _wait(c, sid, lambda s: s["status"] == "running" and s["current_trial"] is not None, 120)
    path = f"/api/sessions/{sid}"
    headers = {"Authorization": str(c.headers["Authorization"])}
    answer = c.get(path)
    answer.raise_for_status()
    if answer.json()["id"] != sid:
        raise RuntimeError(f"GET {path} answered another session: {answer.text[:300]}")
    bare, bare_url = _bare_server(dep.env, answer.content, data_dir)
    load_before = os.getloadavg()
    phases: list[tuple[str, float, float]] = []
    try:
        t0 = time.time()
        seq = sequential(dep.base_url, path, headers, SEQUENTIAL_READS)
        phases.append(("sequential reads", t0, time.time()))
        api_rounds, bare_rounds = [], []
        for k in range(ROUNDS):
            api_rounds.append(load_round(dep.base_url, path, headers))
            phases.append((f"API round {k + 1}", *api_rounds[-1]["window"]))
            bare_rounds.append(load_round(bare_url, "/bare", headers))
            phases.append((f"bare round {k + 1}", *bare_rounds[-1]["window"]))
        still = c.get(path).json()
    finally:
        bare.terminate()
        bare.wait(15)
        c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})
    load_after = os.getloadavg()
    events = c.get(f"/api/sessions/{sid}/events").json()["data"]
    stopped = [e for e in events if e["kind"] == "protective_stop"]
    stops = [e["detail"] for e in stopped]
    # when the live session stopped itself: under the API's load or the bare endpoint's
    stops_during = [phase_of(_epoch(e["at"]), phases) for e in stopped]
    errors = sum(r["errors"] for r in api_rounds + bare_rounds)
    if errors:
        raise RuntimeError(f"{errors} reads did not answer 200")

    def rate(rounds: list[dict[str, Any]]) -> float:
        return sum(r["reads"] for r in rounds) / sum(r["seconds"] for r in rounds)

    api_rate, bare_rate = rate(api_rounds), rate(bare_rounds)
    probe = [t for r in api_rounds for t in r["probe_ms"]]
    every = [t for r in api_rounds for t in r["all_ms"]]
    bare_probe = [t for r in bare_rounds for t in r["probe_ms"]]
    loadavg = {
        "before": [round(x, 2) for x in load_before],
        "after": [round(x, 2) for x in load_after],
    }
    return {
        "api_read_p99_ms_50_clients": {
            "value": _pct(probe, 99),
            "unit": "ms",
            "target": P99_TARGET_MS,
            "p50": _pct(probe, 50),
            "p95": _pct(probe, 95),
            "p99_every_client": _pct(every, 99),
            "samples": len(probe),
            "route": "GET /api/sessions/{id}",
            "load_average": loadavg,
        },
        "api_reads_per_s": {
            "value": round(api_rate, 1),
            "unit": "1/s",
            "target": READS_TARGET,
            "clients": CLIENTS,
            "load_average": loadavg,
        },
        "api_reads_vs_bare_endpoint": {
            "value": round(api_rate / bare_rate, 3),
            "unit": "ratio",
            "target": RATIO_TARGET,
            "bare_reads_per_s": round(bare_rate, 1),
            "bare_p99_ms": _pct(bare_probe, 99),
            "load_average": loadavg,
        },
        "live_session_during_reads": {
            "value": still["status"],
            "unit": "status",
            "protective_stops": stops,
            "stops_during": stops_during,
        },
        "api_read_p99_ms_sequential": {
            "value": _pct(seq, 99),
            "unit": "ms",
            "p50": _pct(seq, 50),
            "samples": len(seq),
        },
    }


def run_api(args: argparse.Namespace) -> int:
    scaled = not args.skip_scaled and _port_open(5432) and _port_open(6379)
    with tempfile.TemporaryDirectory(prefix="rehab-bench-api-") as tmp:
        data_dir = Path(tmp) / "api"
        if not scaled:
            if not args.skip_scaled:
                print("bench api: PostgreSQL or Redis not reachable; SQLite", file=sys.stderr)
            dep = start(data_dir, admin=ADMIN)
            try:
                metrics = measure(dep, data_dir)
            finally:
                dep.stop()
        else:
            import redis
            import sqlalchemy as sa

            name = f"rehab_bench_api_{secrets.token_hex(4)}"
            admin = sa.create_engine(PG_URL, isolation_level="AUTOCOMMIT")
            with admin.connect() as conn:
                conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
            bench_redis = claim_redis_db(redis.Redis.from_url(REDIS_URL))
            try:
                dep = start(
                    data_dir,
                    admin=ADMIN,
                    redis_url=REDIS_URL,
                    database_url=PG_URL.rsplit("/", 1)[0] + f"/{name}",
                )
                try:
                    metrics = measure(dep, data_dir)
                finally:
                    dep.stop()
            finally:
                release_redis_db(bench_redis)
                with admin.connect() as conn:
                    conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
                admin.dispose()
    doc = {
        "benchmark": "api",
        "machine": machine(),
        "database": "postgresql+redis" if scaled else "sqlite",
        "metrics": metrics,
    }
    print(json.dumps(doc, indent=2))
    return 0


def bare_main(argv: list[str] | None = None) -> int:
    """The bare server: the same JSON from memory, through the API's own ``serve``."""
    from fastapi import FastAPI
    from fastapi.responses import Response

    from backend.app import FRAMEWORK_TELEMETRY
    from backend.observability import configure_logging
    from backend.worker.serving import serve

    p = argparse.ArgumentParser(prog="python -m backend.bench_api")
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--payload", type=Path, required=True)
    args = p.parse_args(argv)
    payload = args.payload.read_bytes()
    configure_logging("api")
    sys.setswitchinterval(0.0005)  # as `rehab api`
    app = FastAPI(telemetry=FRAMEWORK_TELEMETRY)  # as the API's

    @app.get("/bare")
    def bare() -> Response:
        return Response(payload, media_type="application/json")

    gc.collect()
    gc.freeze()
    serve(app, host="127.0.0.1", port=args.port, worker=None)
    return 0


if __name__ == "__main__":
    raise SystemExit(bare_main())
