"""Fail-safe session control, against real processes: a session that loses its worker or
its server stops itself, with the cause recorded, and an e-stop sent at any moment of a
session's start is honoured.

The tests assert causes and order (the status, the recorded cause, the commands, which
processes are left, which trials exist), never how fast: the latencies are bench figures.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import bindparam, create_engine, text

from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD, Server, wait_for

LIVE = {"trials": 3, "movement_s": 30.0, "padding_s": 5.0, "rest_s": 0.0}


def _start(tmp: Path, *, restart: bool = False) -> Server:
    from backend.launch import start

    return start(tmp, admin=(ADMIN_EMAIL, ADMIN_PASSWORD), serve=True, create_admin=not restart)


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Server]:
    """`rehab serve`: the API with its worker child, as `make run` starts it."""
    srv = _start(tmp_path)
    try:
        yield srv
    finally:
        srv.stop()


def _patient(c: httpx.Client, code: str) -> int:
    r = c.post("/api/patients", json={"code": code, "affected_side": "left"})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _session(c: httpx.Client, pid: int, pacing: str = "live", **protocol: Any) -> int:
    body = {"patient_id": pid, "kind": "exo3d_fes", "pacing": pacing, "protocol": protocol}
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _get(c: httpx.Client, sid: int) -> dict[str, Any]:
    return dict(c.get(f"/api/sessions/{sid}").json())


def _events(c: httpx.Client, sid: int) -> list[dict[str, Any]]:
    return list(c.get(f"/api/sessions/{sid}/events").json()["data"])


def _db(srv: Server) -> Any:
    return create_engine(f"sqlite:///{srv.data_dir / 'rehab.db'}")


def _pids(srv: Server, *sids: int) -> list[int]:
    engine = _db(srv)
    with engine.connect() as conn:
        rows = conn.execute(
            text("SELECT process_pid FROM rehab_session WHERE id IN :ids").bindparams(
                bindparam("ids", expanding=True)
            ),
            {"ids": list(sids)},
        ).all()
    engine.dispose()
    return [int(r[0]) for r in rows if r[0]]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone for our purpose
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _running(c: httpx.Client, sid: int) -> dict[str, Any]:
    return dict(
        wait_for(lambda: (s := _get(c, sid))["status"] == "running" and s, what=f"{sid} running")
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_to_serve_stops_live_and_held_sessions_and_leaves_no_process(
    tmp_path: Path, sig: signal.Signals
) -> None:
    srv = _start(tmp_path)
    try:
        c = srv.client()
        pid = _patient(c, f"FS-{sig.name}")
        live, held = _session(c, pid, **LIVE), _session(c, pid, **LIVE)
        _running(c, live)
        _running(c, held)
        r = c.post(f"/api/sessions/{held}/control", json={"command": "estop"})
        assert r.status_code == 200, r.text
        procs = _pids(srv, live, held)
        assert len(procs) == 2 and all(_alive(p) for p in procs)
        srv.api.send_signal(sig)
        srv.api.wait(60)  # serve exits by itself: nothing holds it up
    finally:
        srv.stop()
    assert not any(_alive(p) for p in procs), "a session process outlived the server"
    engine = _db(srv)
    with engine.connect() as conn:
        rows = {
            r.id: r
            for r in conn.execute(
                text("SELECT id, status, detail, lease_until, trials_done FROM rehab_session")
            )
        }
        kinds = [
            (r.session_id, r.kind, r.detail)
            for r in conn.execute(text("SELECT session_id, kind, detail FROM session_event"))
        ]
        trials = conn.execute(text("SELECT count(*) FROM trial")).scalar_one()
    engine.dispose()
    for sid in (live, held):
        assert rows[sid].status == "interrupted", rows[sid]
        assert rows[sid].detail == "server shutdown"
        assert rows[sid].lease_until is None
    # the live one made a protective stop with the cause; no 30 s trial finished
    assert any(s == live and k == "protective_stop" and "server shutdown" in d for s, k, d in kinds)
    assert trials == 0

    # after a restart, resume takes the interrupted session up again
    srv2 = _start(tmp_path, restart=True)
    try:
        c = srv2.client()
        r = c.post(f"/api/sessions/{live}/control", json={"command": "resume"})
        assert r.status_code == 200, r.text
        _running(c, live)
        c.post(f"/api/sessions/{live}/control", json={"command": "stop"})
    finally:
        srv2.stop()


def test_kill_9_on_the_worker_interrupts_its_session_and_serve_starts_a_new_worker(
    serve: Server,
) -> None:
    c = serve.client()
    pid = _patient(c, "FS-KILL")
    sid = _session(c, pid, **LIVE)
    s = _running(c, sid)
    worker_pid = int(str(s["worker_id"]).rpartition("-")[2])
    (session_pid,) = _pids(serve, sid)
    os.kill(worker_pid, signal.SIGKILL)
    s = wait_for(lambda: (x := _get(c, sid))["status"] == "interrupted" and x, what="interrupted")
    assert s["detail"] == "worker lost"  # by the session itself, not the lease reaper
    assert any(
        e["kind"] == "protective_stop" and "worker lost" in e["detail"] for e in _events(c, sid)
    )
    wait_for(lambda: not _alive(session_pid), timeout=30, what="the session process to exit")
    # serve has a new worker: a new session runs
    again = _session(c, pid, pacing="batch", trials=1, movement_s=2.0, padding_s=0.5)
    done = wait_for(
        lambda: (x := _get(c, again))["status"] in ("completed", "failed") and x,
        what="a session on the new worker",
    )
    assert done["status"] == "completed", done
    assert done["worker_id"] != s["worker_id"]


def test_an_estop_at_every_moment_of_the_start_is_honoured(serve: Server) -> None:
    c = serve.client()
    pid = _patient(c, "FS-START")

    # at once after the start: queued (it ends stopped) or, when the idle worker claimed
    # it first, starting (latched, it begins held); test_patients_sessions_api has the
    # queued case with no worker at all. Either way it never moves.
    sid = _session(c, pid, **LIVE)
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
    assert r.status_code == 200, r.text
    first = r.json()["status"]
    assert first in ("stopped", "estopped"), r.json()
    assert first == "estopped" or r.json()["ack"]["latched"] is True
    time.sleep(1.0)
    s = _get(c, sid)
    assert s["status"] == first and s["trials_done"] == 0, s
    if first == "estopped":
        c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})

    # starting: latched in the row; the process comes up held, every command zeroed
    sid = _session(c, pid, **LIVE)
    wait_for(
        lambda: _get(c, sid)["status"] in ("starting", "running"),
        interval=0.02,
        what="starting",
    )
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "estopped"
    assert r.json()["ack"]["latched"] is (r.json()["ack"]["commands"] is None)
    wait_for(lambda: _pids(serve, sid), what="the session process")
    time.sleep(2.0)  # well past the start: it must still be held
    s = _get(c, sid)
    assert s["status"] == "estopped" and s["trials_done"] == 0, s
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
    assert r.status_code == 200, r.text  # the process answers now, still held
    c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})

    # first tick: the process answers and zeroes
    sid = _session(c, pid, **LIVE)
    _running(c, sid)
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "estopped"
    ack = r.json()["ack"]
    # the evidence: the plant's commands read back after zeroing, all zero
    assert set(ack["commands"]) >= {"pw_deltoid_us", "pw_triceps_us"}
    assert all(v == 0.0 for v in ack["commands"].values()), ack
    assert ack["zeroed_at"] is not None and ack["latched"] is False
    assert float(r.headers["X-Commands-Zeroed-At"]) == ack["zeroed_at"]
    c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})


def _control_endpoint(srv: Server, sid: int) -> tuple[str, int, str]:
    engine = _db(srv)
    with engine.connect() as conn:
        address, secret = conn.execute(
            text("SELECT control_address, control_secret FROM rehab_session WHERE id = :i"),
            {"i": sid},
        ).one()
    engine.dispose()
    host, _, port = str(address).rpartition(":")
    return host, int(port), str(secret)


def _send(host: str, port: int, message: dict[str, Any]) -> dict[str, Any]:
    import json
    import socket

    with socket.create_connection((host, port), timeout=5) as sock:
        sock.sendall(json.dumps(message).encode() + b"\n")
        return dict(json.loads(sock.makefile("rb").readline()))


def test_the_control_endpoint_refuses_unsigned_forged_and_replayed_commands(
    serve: Server,
) -> None:
    from backend.worker.bus import sign

    c = serve.client()
    sid = _session(c, _patient(c, "FS-AUTH"), **LIVE)
    _running(c, sid)
    host, port, secret = _control_endpoint(serve, sid)
    for message in (
        {"op": "control", "command": "estop"},  # no MAC
        {
            "op": "control",
            "command": "estop",
            **sign("00" * 32, op="control", session_id=sid, command="estop"),
        },  # wrong key
        {
            "op": "control",
            "command": "reset",
            **sign(secret, op="control", session_id=sid, command="estop"),
        },  # MAC of another
        {"op": "subscribe"},
    ):
        ack = _send(host, port, message)
        assert ack["ok"] is False and "not authenticated" in ack["error"], (message, ack)
    assert _get(c, sid)["status"] == "running"
    signed = {
        "op": "control",
        "command": "pause",
        **sign(secret, op="control", session_id=sid, command="pause", user_id=1),
    }
    assert _send(host, port, signed)["ok"] is True
    assert _send(host, port, signed)["ok"] is False  # the same message again: a replay
    events = _events(c, sid)
    assert any(e["kind"] == "pause" and "(user 1)" in e["detail"] for e in events)
    c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})
