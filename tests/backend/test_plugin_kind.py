"""A fourth station kind from a plugin runs end to end through the real API and worker.

The kind (``tests/plugins/toy_kind.py``) is registered only by the setting
``REHAB_STATION_PLUGINS``, which the API, the worker and each spawned session process
honour; nothing in ``backend/`` or ``frontend/`` names it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import Server, start_server, wait_for

ROOT = Path(__file__).resolve().parents[2]
KIND = "toy_joint"


@pytest.fixture(scope="module")
def plugin_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = start_server(
        tmp_path_factory.mktemp("plugin"),
        extra_env={"REHAB_STATION_PLUGINS": "tests.plugins.toy_kind", "PYTHONPATH": str(ROOT)},
    )
    try:
        yield srv
    finally:
        srv.stop()


def test_the_plugin_kind_is_declared_runs_and_reports_unassisted_tracking(
    plugin_server: Server,
) -> None:
    c = plugin_server.client()
    catalog = {p["kind"]: p for p in c.get("/api/protocols").json()["data"]}
    assert KIND in catalog and {"planar_fes", "exo3d_fes", "planar_hybrid"} <= set(catalog)
    declared = {m["name"]: m["unit"] for m in catalog[KIND]["metrics"]}
    assert declared["rms_error_rad"] == "rad" and declared["peak_torque_nm"] == "Nm"
    assert [t["task"] for t in catalog[KIND]["unassisted_tasks"]] == ["free_reach"]

    r = c.post("/api/patients", json={"code": "TOY-1", "affected_side": "left"})
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    r = c.post(
        "/api/sessions",
        json={"patient_id": pid, "kind": KIND, "pacing": "batch", "protocol": {"trials": 2}},
    )
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["trials_total"] == 4  # the kind's plan: start test, 2 trials, end test
    done = wait_for(
        lambda: (
            (s := c.get(f"/api/sessions/{sid}").json())["status"] in ("completed", "failed") and s
        ),
        what="the toy session to end",
    )
    assert done["status"] == "completed", done
    assert done["active"] is False

    trials = c.get(f"/api/sessions/{sid}/trials").json()["data"]
    assert [t["label"] for t in trials] == ["unassisted", "assisted", "assisted", "unassisted"]
    for t in trials:
        assert set(t["metrics"]) <= set(declared), t["metrics"]
        assert t["error_unit"] == catalog[KIND]["error_unit"]
    assert trials[1]["metrics"]["peak_torque_nm"] > 0.0
    assert trials[0]["metrics"]["peak_torque_nm"] == 0.0  # unassisted: the motor is off

    tracking = c.get(f"/api/patients/{pid}/unassisted-tracking").json()["data"]
    assert len(tracking) == 1 and tracking[0]["session_id"] == sid
    start, end = tracking[0]["start"], tracking[0]["end"]
    assert [t["trial_index"] for t in start] == [0] and [t["trial_index"] for t in end] == [3]
    assert start[0]["task"] == "free_reach"
    assert start[0]["title"] == "The reach with the motor off"
    assert start[0]["rms_error"] == pytest.approx(trials[0]["rms_error"])


def test_nothing_in_backend_or_frontend_names_the_plugin_kind() -> None:
    for folder in ("backend", "frontend/src"):
        for path in (ROOT / folder).rglob("*"):
            if path.is_file() and path.suffix in {".py", ".ts", ".tsx"}:
                assert KIND not in path.read_text(errors="replace"), path
