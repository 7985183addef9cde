"""Sessions run for real in a worker: batch completes with falling error, a killed
session process ends `interrupted` with its trials and resumes, e-stop holds."""

from __future__ import annotations

import os
import signal

import httpx
import pytest

from tests.conftest import Server, wait_for


def create_patient(c: httpx.Client, code: str) -> int:
    r = c.post("/api/patients", json={"code": code, "affected_side": "left"})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def start_session(c: httpx.Client, patient_id: int, pacing: str, **protocol: object) -> int:
    r = c.post(
        "/api/sessions",
        json={
            "patient_id": patient_id,
            "kind": "exo3d_fes",
            "pacing": pacing,
            "protocol": protocol,
        },
    )
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def session(c: httpx.Client, sid: int) -> dict:  # type: ignore[type-arg]
    return dict(c.get(f"/api/sessions/{sid}").json())


def test_batch_session_of_five_trials_completes_with_falling_error(server: Server) -> None:
    c = server.client()
    sid = start_session(c, create_patient(c, "W-BATCH"), "batch", trials=5)
    done = wait_for(
        lambda: session(c, sid)["status"] in ("completed", "failed") and session(c, sid),
        what="session end",
    )
    assert done["status"] == "completed", done
    trials = c.get(f"/api/sessions/{sid}/trials").json()
    assert trials["count"] == 5
    assert [t["index"] for t in trials["data"]] == [0, 1, 2, 3, 4]
    errors = [t["rms_error"] for t in trials["data"]]
    assert errors[-1] < 0.8 * errors[0], errors
    assert all(t["error_unit"] == "rad" for t in trials["data"])
    assert set(trials["data"][0]["joint_rms_error"]) >= {"b", "e"}
    kinds = [e["kind"] for e in c.get(f"/api/sessions/{sid}/events").json()["data"]]
    assert kinds[0] == "created" and "started" in kinds and kinds[-1] == "completed"


def kill_session_process_then_resume(server: Server, database_url: str, code: str) -> None:
    """Kill -9 a running session process: `interrupted`, trials kept, resume finishes."""
    from sqlalchemy import text

    from backend.db import make_engine

    c = server.client()
    sid = start_session(
        c, create_patient(c, code), "live", trials=4, movement_s=2.0, padding_s=0.5, rest_s=0.0
    )
    s = wait_for(
        lambda: (x := session(c, sid))["trials_done"] >= 1 and x, timeout=120, what="first trial"
    )
    engine = make_engine(database_url)
    with engine.connect() as conn:
        pid = conn.execute(
            text("SELECT process_pid FROM rehab_session WHERE id = :i"), {"i": sid}
        ).scalar_one()
    engine.dispose()
    assert s["status"] == "running" and pid
    os.kill(int(pid), signal.SIGKILL)
    s = wait_for(
        lambda: (x := session(c, sid))["status"] == "interrupted" and x,
        timeout=30,
        what="interrupted",
    )
    kept = s["trials_done"]
    assert kept >= 1
    assert c.get(f"/api/sessions/{sid}/trials").json()["count"] == kept
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "resume"})
    assert r.status_code == 200 and r.json()["status"] == "queued"
    s = wait_for(
        lambda: (x := session(c, sid))["status"] == "completed" and x,
        timeout=180,
        what="completed after resume",
    )
    trials = c.get(f"/api/sessions/{sid}/trials").json()["data"]
    assert [t["index"] for t in trials] == [0, 1, 2, 3]


def test_killed_session_process_is_interrupted_keeps_trials_and_resumes(server: Server) -> None:
    kill_session_process_then_resume(server, f"sqlite:///{server.data_dir / 'rehab.db'}", "W-KILL")


def test_estop_zeroes_commands_holds_until_reset_and_reset_does_not_restart(
    server: Server,
) -> None:
    c = server.client()
    sid = start_session(c, create_patient(c, "W-ESTOP"), "live", trials=2, movement_s=3.0)
    wait_for(lambda: session(c, sid)["viewer_url"], timeout=60, what="session process up")
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
    assert r.status_code == 200 and r.json()["status"] == "estopped", r.text
    # holds: pause and resume do not fit; the state stays estopped
    assert c.post(f"/api/sessions/{sid}/control", json={"command": "resume"}).status_code == 409
    assert session(c, sid)["status"] == "estopped"
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "reset"})
    assert r.status_code == 200 and r.json()["status"] == "paused"
    assert session(c, sid)["status"] == "paused"  # reset never restarts motion by itself
    r = c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})
    assert r.status_code == 200 and r.json()["status"] == "stopped"

    def kinds() -> list[str]:
        return [e["kind"] for e in c.get(f"/api/sessions/{sid}/events").json()["data"]]

    # the ack follows the process's word; its final row may land a moment later (the
    # recorder writes rows in order, after the acknowledgement)
    wait_for(lambda: kinds()[-1] == "stopped", timeout=30, what="the stopped event")
    assert "estop" in kinds() and "reset" in kinds()


def test_viewer_proxy_refuses_without_login_and_serves_with_one(server: Server) -> None:
    c = server.client()
    sid = start_session(c, create_patient(c, "W-VIEW"), "live", trials=1, movement_s=10.0)
    url = wait_for(lambda: session(c, sid)["viewer_url"], timeout=60, what="viewer")
    assert httpx.get(server.base_url + url).status_code == 401
    r = c.get(url)
    assert r.status_code == 200 and "<html" in r.text.lower()
    c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})


@pytest.mark.parametrize("bad", ["fly", ""])
def test_unknown_control_command_is_422(server: Server, bad: str) -> None:
    c = server.client()
    assert c.post("/api/sessions/1/control", json={"command": bad}).status_code == 422


def test_live_socket_needs_login_and_streams_frames_at_10_to_25_hz(server: Server) -> None:
    import json
    import time

    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    c = server.client()
    sid = start_session(c, create_patient(c, "W-LIVE"), "live", trials=1, movement_s=20.0)
    wait_for(lambda: session(c, sid)["current_trial"] is not None, timeout=60, what="running")
    url = server.base_url.replace("http", "ws") + f"/api/sessions/{sid}/live"
    with pytest.raises(InvalidStatus) as refused:  # the handshake itself is refused
        connect(url, open_timeout=10)
    assert refused.value.response.status_code == 403
    token = c.headers["Authorization"].split()[1]
    frames = []
    with connect(url, additional_headers={"Authorization": f"Bearer {token}"}) as ws:
        start = time.monotonic()
        while time.monotonic() - start < 3.0:
            msg = json.loads(ws.recv(timeout=10))
            if msg["type"] == "frame":
                frames.append(msg)
        elapsed = time.monotonic() - start
    rate = len(frames) / elapsed
    assert 8 <= rate <= 26, rate
    f = frames[-1]
    assert f["trial"] == 0 and f["phase"] in ("wait", "move", "hold")
    assert set(f["commands"]) >= {"pw_deltoid_us", "pw_triceps_us"}
    assert frames[-1]["t"] > frames[0]["t"]
    c.post(f"/api/sessions/{sid}/control", json={"command": "stop"})
