"""The session process's guard, in-process: each lost condition is a protective stop with
its cause, the commands are zeroed, and the reaper enqueues again what the queue lost."""

from __future__ import annotations

import multiprocessing as mp
import time
from typing import Any

import pytest

from backend.config import get_settings
from backend.worker.lease import REQUEUE_AFTER_S, Reaper
from backend.worker.session_process import SessionRun
from sim.kinds import make_station
from sim.patient import ArmAnthropometrics


def _run(app_client: Any, parent: Any = None) -> SessionRun:
    run = SessionRun(1, "worker-test", get_settings(), parent)
    run.station = make_station("planar_hybrid", {"trials": 1}, ArmAnthropometrics())
    run.station.begin_trial(0)
    for _ in range(20):  # commands on the motors
        run.station.tick()
    run._lease_ok_at = time.monotonic()
    return run


def _moving(run: SessionRun) -> bool:
    return any(v != 0.0 for v in run.station.read_back_commands().values())


def test_a_closed_pipe_is_worker_lost_and_stops_with_every_command_zero(
    app_client: Any,
) -> None:
    ours, theirs = mp.Pipe()
    run = _run(app_client, theirs)
    run.endpoint.alive = lambda: True  # type: ignore[method-assign]
    assert run._fault() is None and _moving(run)
    ours.close()
    assert run._fault() == "worker lost"
    run.protective_stop("worker lost")
    assert not _moving(run) and run.station.estopped
    assert run.state == "estopped" and run._ending == "worker lost"
    assert not run.wait_to_start()  # the session ends; it does not wait for a reset


def test_a_shutdown_message_names_its_cause(app_client: Any) -> None:
    ours, theirs = mp.Pipe()
    run = _run(app_client, theirs)
    run.endpoint.alive = lambda: True  # type: ignore[method-assign]
    ours.send(("shutdown", "server shutdown"))
    assert run._fault() == "server shutdown"


def test_an_old_lease_is_lease_lost_and_nothing_more_is_written(app_client: Any) -> None:
    run = _run(app_client)
    run.endpoint.alive = lambda: True  # type: ignore[method-assign]
    run._lease_ok_at = time.monotonic() - get_settings().lease_s + 0.5
    assert run._fault() == "lease lost"
    run.protective_stop("lease lost")
    assert not _moving(run) and run.lost()


def test_a_bus_that_goes_is_one_protective_stop_and_the_session_holds(app_client: Any) -> None:
    run = _run(app_client)
    up = {"v": False}
    run.endpoint.alive = lambda: up["v"]  # type: ignore[method-assign]
    assert run._fault() == "bus lost"
    run.protective_stop("bus lost")
    assert not _moving(run) and run._ending is None and not run.lost()
    assert run._fault() is None  # reported once while it is down
    up["v"] = True
    assert run._fault() is None and not run._bus_down


def test_the_reaper_enqueues_again_only_what_the_queue_lost(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sent: list[int] = []
    monkeypatch.setattr("backend.worker.tasks.enqueue_session", sent.append)
    reaper = Reaper()
    assert reaper.requeue_lost([1, 2], pending={1}, now=0.0) == []
    assert reaper.requeue_lost([1, 2], pending={1}, now=REQUEUE_AFTER_S - 0.1) == []
    assert reaper.requeue_lost([1, 2], pending={1}, now=REQUEUE_AFTER_S) == [2]
    assert sent == [2]
    assert reaper.requeue_lost([1, 2], pending={1, 2}, now=2 * REQUEUE_AFTER_S) == []
    assert reaper.requeue_lost([1], pending=set(), now=2 * REQUEUE_AFTER_S + 1) == []


def test_readiness_names_what_is_missing(app_client: Any) -> None:
    r = app_client.get("/api/ready")
    assert r.status_code == 503  # no worker has been heard from
    body = r.json()
    assert body["checks"]["database"]["ok"] and body["checks"]["queue"]["ok"]
    assert not body["checks"]["workers"]["ok"] and "workers" in body["detail"]
    from backend.db import get_sessionmaker
    from backend.worker.health import beat

    with get_sessionmaker()() as db:
        beat(db=db, worker_id="w-1", sessions=0)
    r = app_client.get("/api/ready")
    assert r.status_code == 200 and r.json()["ready"] is True


def test_the_estop_ack_says_zeroed_only_when_the_read_back_is_zero(app_client: Any) -> None:
    run = _run(app_client)
    run._record = lambda *_a, **_k: None  # type: ignore[method-assign]  (no session row here)
    ack = run.on_control("estop", 7)
    assert ack["ok"] is True and ack["zeroed_at"] >= ack["received_at"]
    assert ack["commands"] and all(v == 0.0 for v in ack["commands"].values())

    broken = _run(app_client)  # a station whose e-stop zeroes nothing: the ack must not lie
    broken._record = lambda *_a, **_k: None  # type: ignore[method-assign]
    broken.station.supervisor.estop = lambda *_a, **_k: None  # type: ignore[method-assign]
    broken.station._zero_commands = lambda: None  # type: ignore[method-assign]
    ack = broken.on_control("estop", 7)
    assert "zeroed_at" not in ack
    assert any(v != 0.0 for v in ack["commands"].values())


def test_a_trial_is_committed_once_after_the_database_comes_back(app_client: Any) -> None:
    from collections import Counter
    from contextlib import contextmanager

    from sqlalchemy import select
    from sqlalchemy.exc import OperationalError

    from backend.db import get_sessionmaker, utcnow
    from backend.sessions.models import Trial
    from backend.worker.session_process import encode_state
    from sim.station import run_trial
    from tests.backend.clinic import make_clinic

    sid = make_clinic(app_client).a.session["id"]
    run = _run(app_client)
    run.session_id, run.patient_id, run.kind = sid, 1, "planar_hybrid"
    run.station.abort_trial()
    result, _ = run_trial(run.station, 0)
    real, down = run.db, {"calls": 3}

    @contextmanager
    def flaky() -> Any:
        if down["calls"] > 0:  # the database is unreachable for three attempts
            down["calls"] -= 1
            raise OperationalError("SELECT 1", {}, Exception("connection refused"))
        with real() as db:
            yield db

    run.db = flaky  # type: ignore[assignment]
    blob = encode_state(run.station.get_state())
    run._commit_trial(result, utcnow(), blob, Counter(), None)
    assert down["calls"] == 0 and run.trials_done == 1
    with get_sessionmaker()() as db:
        rows = list(db.scalars(select(Trial).where(Trial.session_id == sid)))
    assert [t.index for t in rows] == [0]  # once

    down["calls"] = 10**6  # down for good: once the lease is lost, it gives up
    run._lost.set()
    with pytest.raises(OperationalError):
        run._commit_trial(result, utcnow(), blob, Counter(), None)
