"""Prometheus metrics (prometheus-client): what each process type measures.

The API serves ``GET /metrics`` (text exposition format, no login: expose it to the
scraper's network only):

- ``rehab_http_request_duration_seconds{method,route,status}``: latency histogram,
  by route *template* (``/api/sessions/{session_id}``), so ids never become labels;
- ``rehab_sessions{status}``: sessions by status, counted in the database at scrape;
- ``rehab_queue_depth``: sessions waiting in the queue for a worker, at scrape;
- ``rehab_estops_total{outcome}`` and ``rehab_estop_latency_seconds{outcome}``: every
  e-stop command and how long it took to zero the commands (:func:`observe_estop`);
- ``rehab_lease_events_total{event="expired"}``: leases the API's reaper found lapsed.

A worker (``REHAB_WORKER_METRICS_PORT`` > 0) serves its own ``/metrics`` on that port:
its session processes write through prometheus-client's multiprocess mode into
``{data_dir}/metrics/<worker id>/`` (wiped when the worker starts), and the worker
sums them at scrape:

- ``rehab_control_tick_lateness_seconds``: how late each live control tick started
  against its deadline (:func:`observe_tick_lateness`);
- ``rehab_safety_trips_total{kind}``: station safety trips and protective stops
  (:func:`count_safety_trip`);
- ``rehab_lease_events_total{event}``: lease renewals (``renewed``) and losses
  (``lost``) seen by the session processes (:func:`count_lease`).

The worker-side functions work in any process: outside a worker with metrics on,
they count into the process's own registry (the API's ``/metrics`` shows them).
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import threading
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path
from typing import Any

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Histogram,
    generate_latest,
)
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector

log = logging.getLogger(__name__)

__all__ = [
    "CONTENT_TYPE_LATEST",
    "REGISTRY",
    "count_lease",
    "count_safety_trip",
    "observe_estop",
    "observe_http",
    "observe_tick_lateness",
    "render",
    "start_worker_metrics",
]

#: the API's registry (its own, not prometheus-client's global one)
REGISTRY = CollectorRegistry(auto_describe=True)

_HTTP = Histogram(
    "rehab_http_request_duration_seconds",
    "HTTP request latency by route template",
    ["method", "route", "status"],
    buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0),
    registry=REGISTRY,
)
_ESTOPS = Counter("rehab_estops", "e-stop commands by outcome", ["outcome"], registry=REGISTRY)
_ESTOP_LATENCY = Histogram(
    "rehab_estop_latency_seconds",
    "e-stop latency: command received to every command read back zero",
    ["outcome"],
    buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5),
    registry=REGISTRY,
)

TICK_BUCKETS = (0.0001, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 1.0)


def observe_http(method: str, route: str, status: int, seconds: float) -> None:
    _HTTP.labels(method, route, str(status)).observe(seconds)


def observe_estop(seconds: float, outcome: str) -> None:
    """One e-stop: ``seconds`` from the command to zeroed commands; ``outcome`` e.g.
    ``zeroed``, ``latched`` (not started yet), ``not_zeroed``, ``failed``."""
    _ESTOPS.labels(outcome).inc()
    _ESTOP_LATENCY.labels(outcome).observe(max(0.0, float(seconds)))


# -- worker side (lazily made: multiprocess mode must be chosen first) ------------------


class _WorkerMetrics:
    def __init__(self, registry: CollectorRegistry | None) -> None:
        self.tick_lateness = Histogram(
            "rehab_control_tick_lateness_seconds",
            "how late each live control tick started against its deadline",
            buckets=TICK_BUCKETS,
            registry=registry,
        )
        self.safety_trips = Counter(
            "rehab_safety_trips",
            "safety trips and protective stops of session processes, by kind",
            ["kind"],
            registry=registry,
        )
        self.lease = Counter(
            "rehab_lease_events",
            "session leases: renewed, lost (session process) and expired (API reaper)",
            ["event"],
            registry=registry,
        )


_worker_lock = threading.Lock()
_worker: _WorkerMetrics | None = None


def _multiprocess() -> bool:
    return bool(os.environ.get("PROMETHEUS_MULTIPROC_DIR"))


def _worker_metrics() -> _WorkerMetrics:
    global _worker
    if _worker is None:
        with _worker_lock:
            if _worker is None:
                # multiprocess: values go to files the worker sums; never to a registry
                _worker = _WorkerMetrics(None if _multiprocess() else REGISTRY)
    return _worker


def observe_tick_lateness(seconds: float) -> None:
    _worker_metrics().tick_lateness.observe(max(0.0, float(seconds)))


def count_safety_trip(kind: str) -> None:
    _worker_metrics().safety_trips.labels(_label(kind)).inc()


def count_lease(event: str) -> None:
    _worker_metrics().lease.labels(_label(event)).inc()


def _label(value: str) -> str:
    """A short, bounded label value (causes come from code, but keep them tidy)."""
    return re.sub(r"[^a-z0-9_]+", "_", str(value).lower()).strip("_")[:40] or "unknown"


# -- the API's scrape-time gauges ----------------------------------------------------------


class _SessionsCollector(Collector):
    """Sessions by status and the queue's depth, read when scraped."""

    def collect(self) -> Iterable[Any]:
        from sqlalchemy import func, select

        from backend.db import get_sessionmaker
        from backend.sessions.lifecycle import STATUSES
        from backend.sessions.models import RehabSession

        try:
            with get_sessionmaker()() as db:
                counts = dict(
                    db.execute(
                        select(RehabSession.status, func.count()).group_by(RehabSession.status)
                    ).all()
                )
        except Exception as exc:  # the database is away: no sample rather than a wrong one
            log.warning("metrics: sessions not counted: %s", exc)
        else:
            sessions = GaugeMetricFamily(
                "rehab_sessions", "sessions by status (at scrape)", labels=["status"]
            )
            for status in STATUSES:
                sessions.add_metric([status], float(counts.get(status, 0)))
            yield sessions
        try:
            from backend.worker.queue import huey

            depth = float(huey.pending_count())
        except Exception as exc:
            log.warning("metrics: queue depth not read: %s", exc)
        else:
            yield GaugeMetricFamily(
                "rehab_queue_depth", "sessions waiting in the queue for a worker", value=depth
            )

    def describe(self) -> Iterable[Any]:
        return []  # computed at scrape; nothing to check at registration


REGISTRY.register(_SessionsCollector())


def render() -> bytes:
    """The API's metrics in the text exposition format."""
    _worker_metrics()  # the worker-side families too (expiries come from the reaper here)
    return generate_latest(REGISTRY)


# -- a worker's metrics port ---------------------------------------------------------------


@lru_cache(maxsize=1)
def start_worker_metrics() -> Path | None:
    """In a worker: multiprocess mode for its session processes and a metrics port.

    Call before the worker starts a session process (they inherit the environment).
    Does nothing with ``REHAB_WORKER_METRICS_PORT=0`` (the default). Returns the
    multiprocess directory.
    """
    from prometheus_client import multiprocess, start_http_server, values

    from backend.config import get_settings

    settings = get_settings()
    if settings.worker_metrics_port == 0:
        return None
    global _worker
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", settings.worker_id)
    path = (settings.data_dir / "metrics" / safe).resolve()
    shutil.rmtree(path, ignore_errors=True)  # a restart starts its counters again
    path.mkdir(parents=True, exist_ok=True)
    os.environ["PROMETHEUS_MULTIPROC_DIR"] = str(path)
    # prometheus-client picks its value class when imported: switch this process over
    # too (its own lease renewals count), and make the worker metrics afresh
    values.ValueClass = values.get_value_class()
    with _worker_lock:
        _worker = None
    registry = CollectorRegistry()
    multiprocess.MultiProcessCollector(registry, path=str(path))
    try:
        start_http_server(
            settings.worker_metrics_port, addr=settings.worker_metrics_host, registry=registry
        )
    except OSError as exc:
        log.error(
            "worker metrics port %s:%s not opened: %s",
            settings.worker_metrics_host,
            settings.worker_metrics_port,
            exc,
        )
        return path
    log.info(
        "worker metrics on http://%s:%s/metrics",
        settings.worker_metrics_host,
        settings.worker_metrics_port,
    )
    return path
