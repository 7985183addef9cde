"""`rehab bench study --json`: an in-silico study's throughput on one and two workers, and a
live session's e-stop latency and missed deadlines while the study saturates the workers.

Three fresh embedded deployments (SQLite, the SqliteHuey queue with priorities):

1. one worker with one thread: the study (default 2 arms x 20 patients x 6 sessions,
   exo3d_fes phase lead vs Newton) to its end; ``study_sessions_per_s_1_worker`` is the
   study's own rate (completed sessions / (last finish - first start));
2. two workers with one thread each: the same study; ``study_scaling_efficiency`` is
   rate(2) / (2 x rate(1)), both measured in this one run;
3. two workers with two threads each and one study slot each (so both workers run study
   sessions and a live session still finds a thread): while the study runs, a live
   session is e-stopped, reset and resumed ``--estop-samples`` times;
   ``study_live_session_estop_p99_ms`` is the 99th percentile from sending the e-stop to
   the session process zeroing its commands, and ``study_live_missed_deadlines`` the
   control ticks its trials missed meanwhile.
"""

from __future__ import annotations

import argparse
import json
import random
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from backend.bench import ESTOP_BOUND_MS, _session, _wait, machine
from backend.launch import Deployment, start

ADMIN = ("bench-admin@example.org", "bench-admin-password-1")
RESEARCHER = ("bench-researcher@example.org", "bench-researcher-password-1")
#: a short batch session: three assisted trials of a 4 s movement, no unassisted tests
PROTOCOL = {"trials": 3, "movement_s": 4.0, "padding_s": 1.0, "rest_s": 0.0}


def study_body(kind: str, patients: int, sessions: int, seed: int) -> dict[str, Any]:
    if kind == "exo3d_fes":
        arms = [
            {"name": "phase lead", "kind": kind, "protocol": {**PROTOCOL}},
            {"name": "newton", "kind": kind, "protocol": {**PROTOCOL, "algorithm": "newton"}},
        ]
        outcomes = ["hand_rms_error_m", "fmaue", "arat"]
    else:
        base = {"trials": 3, "rest_s": 0.0, "identification": "never"}
        arms = [
            {"name": "phase lead", "kind": kind, "protocol": {**base, "ilc_law": "phase_lead"}},
            {"name": "adjoint", "kind": kind, "protocol": {**base, "ilc_law": "adjoint"}},
        ]
        outcomes = ["rms_error_mm", "fmaue", "arat"]
    return {
        "name": f"bench {kind}",
        "population": {"preset": "chronic_stroke", "seed": seed},
        "n_patients": patients,
        "arms": arms,
        "sessions_per_patient": sessions,
        "outcomes": outcomes,
    }


def _deployment(tmp: Path, workers: int, threads: int, study_slots: int) -> Deployment:
    return start(
        tmp,
        admin=ADMIN,
        workers=workers,
        extra_env={
            "REHAB_WORKER_THREADS": str(threads),
            "REHAB_STUDY_SESSIONS_PER_WORKER": str(study_slots),
        },
    )


def _researcher(dep: Deployment) -> httpx.Client:
    admin = dep.client()
    site = admin.post("/api/sites", json={"code": "BENCH", "name": "Bench"}).json()
    admin.post(
        "/api/users",
        json={
            "email": RESEARCHER[0],
            "password": RESEARCHER[1],
            "role": "researcher",
            "site_id": site["id"],
        },
    ).raise_for_status()
    return dep.client(*RESEARCHER)


def _run_to_end(c: httpx.Client, body: dict[str, Any], timeout_s: float) -> dict[str, Any]:
    r = c.post("/api/studies", json=body)
    r.raise_for_status()
    sid = r.json()["id"]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        s: dict[str, Any] = c.get(f"/api/studies/{sid}").json()
        if s["status"] in ("completed", "cancelled"):
            return s
        time.sleep(1.0)
    raise RuntimeError(f"study {sid} not over after {timeout_s:.0f} s")


def throughput(
    tmp: Path, workers: int, body: dict[str, Any], timeout_s: float
) -> tuple[float, dict[str, Any]]:
    dep = _deployment(tmp, workers=workers, threads=1, study_slots=1)
    try:
        study = _run_to_end(_researcher(dep), body, timeout_s)
        results = dep.client(*RESEARCHER).get(f"/api/studies/{study['id']}/results").json()
    finally:
        dep.stop()
    rate = study["progress"]["rate_sessions_per_s"]
    if study["status"] != "completed" or not rate:
        raise RuntimeError(f"study did not complete on {workers} worker(s): {study['progress']}")
    return float(rate), results


def live_during_study(
    tmp: Path, body: dict[str, Any], n_estop: int
) -> tuple[list[float], float, int]:
    """E-stop latencies (ms) of a live session while the study runs, its missed deadlines,
    and how many study sessions were active at each e-stop (the smallest)."""
    dep = _deployment(tmp, workers=2, threads=2, study_slots=1)
    try:
        c = _researcher(dep)
        admin = dep.client()
        study = c.post("/api/studies", json=body).json()
        deadline = time.monotonic() + 300
        while c.get(f"/api/studies/{study['id']}").json()["progress"]["sessions_done"] < 1:
            if time.monotonic() > deadline:
                raise RuntimeError("the study did not start")
            time.sleep(0.5)
        r = admin.post("/api/patients", json={"code": "LIVE", "affected_side": "left"})
        r.raise_for_status()
        sid = _session(
            admin, r.json()["id"], "live", trials=10, movement_s=30.0, padding_s=5.0, rest_s=0.0
        )
        _wait(admin, sid, lambda s: s["current_trial"] is not None and s["status"] == "running")
        rng = random.Random(1)
        out: list[float] = []
        busy = []
        for _ in range(n_estop):
            time.sleep(0.05 + rng.random() * 0.05)
            busy.append(c.get(f"/api/studies/{study['id']}").json()["progress"]["sessions_active"])
            sent = time.time()
            r = admin.post(f"/api/sessions/{sid}/control", json={"command": "estop"})
            r.raise_for_status()
            out.append((float(r.headers["X-Commands-Zeroed-At"]) - sent) * 1000.0)
            for command in ("reset", "resume"):
                admin.post(f"/api/sessions/{sid}/control", json={"command": command})
        admin.post(f"/api/sessions/{sid}/control", json={"command": "stop"})
        time.sleep(2.0)
        trials = admin.get(f"/api/sessions/{sid}/trials").json()["data"]
        missed = sum(float((t.get("timing") or {}).get("missed_deadlines", 0)) for t in trials)
        c.post(f"/api/studies/{study['id']}/control", json={"command": "cancel"})
    finally:
        dep.stop()
    return out, missed, min(busy) if busy else 0


def run_study_bench(args: argparse.Namespace) -> int:
    kind = getattr(args, "station", None) or "exo3d_fes"
    if kind not in ("exo3d_fes", "planar_fes"):
        kind = "exo3d_fes"
    patients = int(getattr(args, "patients", 20) or 20)
    sessions = int(getattr(args, "study_sessions", 6) or 6)
    body = study_body(kind, patients, sessions, seed=16)
    timeout_s = float(getattr(args, "study_timeout_s", 6 * 3600) or 6 * 3600)
    n_estop = int(getattr(args, "estop_samples", 30) or 30)
    metrics: dict[str, Any] = {"machine": machine(), "study": {k: body[k] for k in body}}
    with tempfile.TemporaryDirectory(prefix="rehab-bench-study-") as tmp:
        root = Path(tmp)
        one, res1 = throughput(root / "one", 1, body, timeout_s)
        two, res2 = throughput(root / "two", 2, body, timeout_s)
        latencies, missed, busy = live_during_study(root / "live", body, n_estop)
    p99 = float(np.percentile(latencies, 99))
    metrics.update(
        {
            "study_sessions_per_s_1_worker": {"value": round(one, 4), "unit": "sessions/s"},
            "study_sessions_per_s_2_workers": {"value": round(two, 4), "unit": "sessions/s"},
            "study_scaling_efficiency": {
                "value": round(two / (2 * one), 3),
                "target": 0.8,
                "unit": "1",
            },
            "study_live_session_estop_p99_ms": {
                "value": round(p99, 2),
                "bound": ESTOP_BOUND_MS,
                "unit": "ms",
                "samples": len(latencies),
                "study_sessions_active_at_least": busy,
            },
            "study_live_missed_deadlines": {"value": missed, "target": 0},
            "study_same_results_1_and_2_workers": res1["summaries"] == res2["summaries"]
            and res1["comparisons"] == res2["comparisons"],
            "study_results_last_session": [
                c for c in res2["comparisons"] if c["measure"] == "last_session"
            ],
        }
    )
    print(json.dumps(metrics, indent=2))
    return 0
