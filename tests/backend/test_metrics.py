"""Metrics and structured logs.

In process: ``/metrics`` parses with prometheus-client's own parser and shows request
latency by route template and sessions by status; the request id goes in and out and
onto the log records. Live: after a live session with an e-stop on a real deployment
(`rehab api` + `rehab worker` with a metrics port), the API shows the e-stop counter and
latency histogram, and the worker shows its session process's control-tick lateness
histogram and lease renewals.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families
from prometheus_client.samples import Sample

from backend.launch import free_port
from tests.conftest import Server, start_server, wait_for


def samples(text: str) -> dict[str, list[Sample]]:
    """Every sample of an exposition, by metric family name (parsed, so the text is valid)."""
    out: dict[str, list[Sample]] = {}
    for family in text_string_to_metric_families(text):
        out[family.name] = list(family.samples)
    return out


def value(found: dict[str, list[Sample]], family: str, name: str, **labels: str) -> float:
    """The sum of the samples ``name`` of ``family`` whose labels include ``labels``."""
    return sum(
        s.value
        for s in found.get(family, [])
        if s.name == name and all(s.labels.get(k) == v for k, v in labels.items())
    )


def test_metrics_parse_and_show_latency_by_route_template_and_sessions_by_status(
    app_client: TestClient,
) -> None:
    http = "rehab_http_request_duration_seconds"

    def counts() -> dict[tuple[str, str], float]:
        found = samples(app_client.get("/metrics").text)
        return {
            (s.labels["route"], s.labels["status"]): s.value
            for s in found.get(http, [])
            if s.name == f"{http}_count"
        }

    before = counts()  # the registry is the process's: earlier tests counted too
    for _ in range(3):
        assert app_client.get("/api/health").status_code == 200
    assert app_client.get("/api/patients/12345").status_code == 401
    assert app_client.get("/api/no-such-route").status_code == 404
    r = app_client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    found = samples(r.text)
    after = counts()

    def added(route: str, status: str) -> float:
        return after.get((route, status), 0) - before.get((route, status), 0)

    assert added("/api/health", "200") == 3
    # the template, never the id: ids would make one series per object
    assert added("/api/patients/{patient_id}", "401") == 1
    assert not any("12345" in s.labels.get("route", "") for s in found[http])
    assert added("<unmatched>", "404") == 1
    statuses = {s.labels["status"] for s in found["rehab_sessions"]}
    assert {"queued", "running", "completed", "estopped"} <= statuses
    assert all(s.value == 0 for s in found["rehab_sessions"])  # a fresh database
    # the queue is the process's too (earlier tests may have left tasks in it): the
    # gauge says what the queue holds at the scrape
    from backend.worker.queue import huey

    assert [s.value for s in found["rehab_queue_depth"]] == [float(huey.pending_count())]


def test_the_request_id_goes_in_and_out_and_onto_the_log_records(
    app_client: TestClient, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.INFO, logger="backend.request"):
        r = app_client.get("/api/health", headers={"X-Request-ID": "ops-check.42"})
        assert r.headers["X-Request-ID"] == "ops-check.42"
        made = app_client.get("/api/health").headers["X-Request-ID"]
        assert len(made) == 32 and int(made, 16) >= 0  # a fresh uuid4, hex
        bad = app_client.get("/api/health", headers={"X-Request-ID": 'x" y' + "z" * 200})
        assert bad.headers["X-Request-ID"] != 'x" y' + "z" * 200  # not echoed: replaced
    lines = [rec for rec in caplog.records if rec.getMessage() == "request"]
    assert [getattr(rec, "request_id", None) for rec in lines][:2] == ["ops-check.42", made]
    assert getattr(lines[0], "route", None) == "/api/health"
    assert getattr(lines[0], "status", None) == 200


def test_the_json_formatter_writes_one_object_per_record_with_the_request_id() -> None:
    from backend.observability import JsonFormatter, request_context

    formatter = JsonFormatter("worker")
    logger = logging.getLogger("backend.test")
    with request_context("abc123"):
        record = logger.makeRecord(
            "backend.test",
            logging.WARNING,
            __file__,
            1,
            "session %s: %s",
            (7, "x"),
            None,
            extra={"session_id": 7},
        )
        entry = json.loads(formatter.format(record))
    assert entry["msg"] == "session 7: x" and entry["level"] == "warning"
    assert entry["request_id"] == "abc123" and entry["session_id"] == 7
    assert entry["process"] == "worker" and entry["logger"] == "backend.test"
    try:
        raise RuntimeError("boom")
    except RuntimeError:
        import sys

        record = logger.makeRecord(
            "backend.test", logging.ERROR, __file__, 1, "failed", (), sys.exc_info()
        )
    entry = json.loads(formatter.format(record))
    assert "request_id" not in entry and "RuntimeError: boom" in entry["exc"]


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, int]]:
    port = free_port()
    srv = start_server(
        tmp_path_factory.mktemp("metrics"),
        extra_env={"REHAB_WORKER_METRICS_PORT": str(port)},
    )
    try:
        yield srv, port
    finally:
        srv.stop()


def test_after_a_live_session_the_api_shows_estops_and_the_worker_tick_lateness(
    deployment: tuple[Server, int],
) -> None:
    srv, port = deployment
    with closing(srv.client()) as c:
        r = c.post("/api/patients", json={"code": "M-LIVE", "affected_side": "left"})
        assert r.status_code == 201, r.text
        r = c.post(
            "/api/sessions",
            json={
                "patient_id": r.json()["id"],
                "kind": "exo3d_fes",
                "pacing": "live",
                "protocol": {"trials": 2, "movement_s": 3.0},
            },
        )
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        created = c.get(f"/api/sessions/{sid}/events").json()["data"][0]
        assert created["kind"] == "created" and "[request " in created["detail"]

        def worker_metrics() -> dict[str, list[Sample]]:
            return samples(httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=10).text)

        tick = "rehab_control_tick_lateness_seconds"
        wait_for(
            lambda: value(worker_metrics(), tick, f"{tick}_count") >= 20,
            timeout=120,
            what="live control ticks counted by the worker",
        )
        r = c.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
        assert r.status_code == 200 and r.json()["status"] == "estopped", r.text
        assert c.post(f"/api/sessions/{sid}/control", json={"command": "stop"}).status_code == 200
        api = samples(c.get("/metrics").text)

    assert value(api, "rehab_estops", "rehab_estops_total") == 1
    est = "rehab_estop_latency_seconds"
    assert value(api, est, f"{est}_count") == 1
    assert value(api, est, f"{est}_bucket", le="+Inf") == 1
    http = "rehab_http_request_duration_seconds"
    route = "/api/sessions/{session_id}/control"
    assert value(api, http, f"{http}_count", route=route, method="POST") == 2
    assert value(api, "rehab_sessions", "rehab_sessions", status="stopped") == 1

    worker = worker_metrics()
    count = value(worker, tick, f"{tick}_count")
    assert count >= 20
    assert value(worker, tick, f"{tick}_bucket", le="+Inf") == count  # cumulative buckets
    assert value(worker, tick, f"{tick}_sum") >= 0
    assert value(worker, "rehab_lease_events", "rehab_lease_events_total", event="renewed") >= 1
    assert Path(srv.data_dir / "metrics").is_dir()  # the multiprocess files of the worker
