"""planar_fes through the real worker: identification, unassisted and assisted trials are
committed with their labels, the fitted muscle model is stored and listed for the patient,
the next session reuses it (no identification) and continues the patient's recovery; the
patient's unassisted errors at the start and end of each session are listed."""

from __future__ import annotations

import httpx
import pytest

from tests.conftest import Server, wait_for

PROTOCOL = {"trials": 2, "tasks": [{"angle_deg": 20, "speed": "fast"}], "rest_s": 0.0}


def create_patient(c: httpx.Client, code: str) -> int:
    r = c.post("/api/patients", json={"code": code, "affected_side": "right"})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def run_session(c: httpx.Client, patient_id: int, **protocol: object) -> dict:  # type: ignore[type-arg]
    r = c.post(
        "/api/sessions",
        json={
            "patient_id": patient_id,
            "kind": "planar_fes",
            "pacing": "batch",
            "protocol": protocol,
        },
    )
    assert r.status_code == 201, r.text
    sid = int(r.json()["id"])
    done = wait_for(
        lambda: (
            (s := c.get(f"/api/sessions/{sid}").json())["status"] in ("completed", "failed") and s
        ),
        timeout=600,
        what="planar_fes session end",
    )
    assert done["status"] == "completed", done
    return dict(done)


def test_planar_fes_session_identifies_tracks_and_stores_the_muscle_model(server: Server) -> None:
    c = server.client()
    pid = create_patient(c, "PF-E2E")
    assert c.get(f"/api/patients/{pid}/muscle-models").json() == {"data": [], "count": 0}

    first = run_session(c, pid, **PROTOCOL)
    assert first["trials_total"] == first["trials_done"] == 1 + 4 + 2 + 4
    assert first["error_unit"] == "mm"
    trials = c.get(f"/api/sessions/{first['id']}/trials").json()["data"]
    labels = [t["label"] for t in trials]
    assert labels == ["identification"] + ["unassisted"] * 4 + ["assisted"] * 2 + ["unassisted"] * 4
    assert trials[0]["metrics"]["vaf_percent"] > 90.0
    assisted = [t for t in trials if t["label"] == "assisted"]
    assert all(t["metrics"]["mean_pulse_width_us"] > 0 for t in assisted)
    assert all(t["metrics"]["peak_pulse_width_us"] <= 300.0 for t in assisted)
    samples = c.get(f"/api/sessions/{first['id']}/trials/{assisted[0]['index']}/samples").json()
    assert {"pw_triceps_us", "elbow", "elbow_ref", "error_mm"} <= set(samples["columns"])

    models = c.get(f"/api/patients/{pid}/muscle-models").json()
    assert models["count"] == 1
    model = models["data"][0]
    assert model["muscle"] == "triceps" and model["session_id"] == first["id"]
    assert model["vaf"] == trials[0]["metrics"]["vaf_percent"]
    assert set(model["params"]) >= {"peak_torque_nm", "threshold_us", "natural_frequency_rad_s"}

    # a recent model: no identification this time
    second = run_session(c, pid, **{**PROTOCOL, "unassisted_tracking": False})
    assert second["trials_total"] == 2
    labels2 = [t["label"] for t in c.get(f"/api/sessions/{second['id']}/trials").json()["data"]]
    assert "identification" not in labels2
    assert c.get(f"/api/patients/{pid}/muscle-models").json()["count"] == 1

    # the patient page's unassisted errors: only the first session tracked unassisted
    tracking = c.get(f"/api/patients/{pid}/unassisted-tracking").json()
    assert tracking["count"] == len(tracking["data"]) == 1
    row = tracking["data"][0]
    assert (row["session_id"], row["kind"], row["error_unit"]) == (first["id"], "planar_fes", "mm")
    unassisted = [t for t in trials if t["label"] == "unassisted"]
    standard = {"a20_slow", "a20_fast", "a40_slow", "a40_fast"}
    for block, expected in (("start", unassisted[:4]), ("end", unassisted[4:])):
        got = row[block]
        assert [t["trial_index"] for t in got] == [t["index"] for t in expected]
        assert [t["rms_error"] for t in got] == [t["rms_error"] for t in expected]
        assert {t["task"] for t in got} == standard
        assert "20 deg line, slow (7.5 s)" in {t["title"] for t in got}
        mean = sum(t["rms_error"] for t in expected) / 4
        assert row[f"{block}_mean"] == pytest.approx(mean) and mean > 0


def test_muscle_models_need_a_login_and_an_existing_patient(server: Server) -> None:
    assert httpx.get(f"{server.base_url}/api/patients/1/muscle-models").status_code == 401
    assert server.client().get("/api/patients/999999/muscle-models").status_code == 404
    assert httpx.get(f"{server.base_url}/api/patients/1/unassisted-tracking").status_code == 401
    assert server.client().get("/api/patients/999999/unassisted-tracking").status_code == 404


def test_nonsense_planar_fes_protocols_get_a_422_naming_the_field(server: Server) -> None:
    c = server.client()
    pid = create_patient(c, "PF-422")
    for protocol, field in (
        ({"tasks": [{"angle_deg": 33}]}, "tasks"),
        ({"trials": 1, "tasks": [{"angle_deg": 20}, {"angle_deg": 40}]}, "tasks"),
        ({"max_pulse_width_us": 400}, "max_pulse_width_us"),
        ({"ilc_law": "magic"}, "ilc_law"),
        ({"ilc_gain": -1}, "ilc_gain"),
    ):
        r = c.post(
            "/api/sessions",
            json={"patient_id": pid, "kind": "planar_fes", "pacing": "batch", "protocol": protocol},
        )
        assert r.status_code == 422, (protocol, r.text)
        assert any(field in d["loc"] for d in r.json()["errors"]), r.json()
