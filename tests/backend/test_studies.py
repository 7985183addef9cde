"""In-silico studies (#16): creation, randomisation, access, results, and a small study run
end to end through the API twice from the same seed on fresh databases."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy import stats

from backend.studies import execution, results, service
from tests.backend.clinic import Clinic, make_clinic
from tests.conftest import start_server, wait_for

#: the end-to-end study's outcomes: a declared metric and the simulated scales
E2E_OUTCOMES = ["hand_rms_error_m", "fmaue", "arat"]
#: very short trials: one assisted trial of a 2 s movement, the unassisted tests around it
SHORT = {"trials": 1, "movement_s": 2.0, "padding_s": 0.0, "rest_s": 0.0}


def study_body(**extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "phase lead vs Newton",
        "population": {"preset": "chronic_stroke", "seed": 11},
        "n_patients": 6,
        "arms": [
            {"name": "phase lead", "kind": "exo3d_fes", "protocol": {**SHORT}},
            {"name": "newton", "kind": "exo3d_fes", "protocol": {**SHORT, "algorithm": "newton"}},
        ],
        "sessions_per_patient": 2,
        "outcomes": ["unassisted_error", "fmaue", "arat"],
    }
    for arm in body["arms"]:
        arm["protocol"]["unassisted_tracking"] = True
    body.update(extra)
    return body


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def test_a_researcher_creates_a_randomised_study_of_hidden_virtual_patients(
    app_client: TestClient, clinic: Clinic
) -> None:
    r = app_client.post("/api/studies", json=study_body(), headers=clinic.a.researcher)
    assert r.status_code == 201, r.text
    study = r.json()
    assert study["status"] == "running" and study["site_id"] == clinic.a.site_id
    arms = [p["arm"] for p in study["patients"]]
    # seeded, stored and balanced: 3 and 3, the same allocation as the function gives
    assert sorted(arms) == ["newton"] * 3 + ["phase lead"] * 3
    names = ["phase lead", "newton"]
    assert arms == [names[a] for a in service.randomise(11, 6, 2)]
    progress = study["progress"]
    assert progress["sessions_total"] == 12 and progress["sessions_done"] == 0
    assert progress["sessions_active"] == 6  # one queued session per patient, not twelve
    # every study patient is a simulated patient row of the study, out of the clinical list
    pid = study["patients"][0]["patient_id"]
    patient = app_client.get(f"/api/patients/{pid}", headers=clinic.a.researcher).json()
    assert patient["population_preset"] == "chronic_stroke"
    assert patient["population_seed"] == service.patient_seeds(11, 6)[0]
    listed = app_client.get("/api/patients", headers=clinic.a.therapist).json()
    assert [p["code"] for p in listed["data"]] == ["SECRET-A"]
    # the same body again draws the same cohort and allocation
    again = app_client.post("/api/studies", json=study_body(), headers=clinic.a.researcher)
    assert [p["arm"] for p in again.json()["patients"]] == arms


def test_therapists_do_not_run_studies_and_other_sites_do_not_see_them(
    app_client: TestClient, clinic: Clinic
) -> None:
    r = app_client.post("/api/studies", json=study_body(), headers=clinic.a.therapist)
    assert r.status_code == 403, r.text
    r = app_client.post(
        "/api/studies", json=study_body(site_id=clinic.b.site_id), headers=clinic.a.researcher
    )
    assert r.status_code == 403, r.text
    sid = app_client.post("/api/studies", json=study_body(), headers=clinic.a.researcher).json()[
        "id"
    ]
    for who in (clinic.b.researcher, clinic.a.therapist):
        assert app_client.get(f"/api/studies/{sid}", headers=who).status_code == 404
        r = app_client.post(f"/api/studies/{sid}/control", json={"command": "pause"}, headers=who)
        assert r.status_code == 404
    audit = app_client.get("/api/audit", params={"limit": 200}, headers=clinic.admin).json()
    rows = audit.get("data", audit.get("items", []))
    kinds = {(e["action"], e["object_type"]) for e in rows}
    assert ("create", "study") in kinds and ("permission_denied", "study") in kinds


def test_pause_resume_cancel_are_audited_and_follow_the_study_state(
    app_client: TestClient, clinic: Clinic
) -> None:
    h = clinic.a.researcher
    sid = app_client.post("/api/studies", json=study_body(), headers=h).json()["id"]
    ctl = f"/api/studies/{sid}/control"
    assert app_client.post(ctl, json={"command": "resume"}, headers=h).status_code == 409
    assert app_client.post(ctl, json={"command": "pause"}, headers=h).json()["status"] == "paused"
    assert app_client.post(ctl, json={"command": "resume"}, headers=h).json()["status"] == "running"
    out = app_client.post(ctl, json={"command": "cancel"}, headers=h).json()
    assert out["status"] == "cancelled"
    # no worker ran: every queued session was stopped, none is left to run
    assert out["progress"]["sessions_active"] == 0
    assert app_client.post(ctl, json={"command": "bogus"}, headers=h).status_code == 422
    audit = app_client.get("/api/audit", params={"limit": 200}, headers=clinic.admin).json()
    rows = audit.get("data", audit.get("items", []))
    controls = [e["detail"] for e in rows if e["action"] == "session_control"]
    assert sorted(c for c in controls if c in ("pause", "resume", "cancel")) == [
        "cancel",
        "pause",
        "resume",
    ]


@pytest.mark.parametrize(
    "change, where",
    [
        ({"outcomes": ["no_such_metric"]}, "outcomes"),
        ({"n_patients": 1}, "n_patients"),
        ({"arms": []}, "arms"),
        ({"arms": [{"name": "x", "kind": "martian", "protocol": {}}]}, "kind"),
        ({"arms": [{"name": "x", "kind": "exo3d_fes", "protocol": {"trials": 0}}]}, "trials"),
        ({"arms": [{"name": "x", "kind": "exo3d_fes", "protocol": {}}]}, "unassisted_tracking"),
        ({"population": {"preset": "chronic_stroke", "seed": 1, "overrides": {"x": 1}}}, "x"),
        ({"sessions_per_patient": 0}, "sessions_per_patient"),
    ],
)
def test_bad_studies_are_a_422_naming_the_field(
    app_client: TestClient, clinic: Clinic, change: dict[str, Any], where: str
) -> None:
    r = app_client.post("/api/studies", json=study_body(**change), headers=clinic.a.researcher)
    assert r.status_code == 422, r.text
    assert where in r.text


def test_welch_difference_ci_and_p_match_scipy() -> None:
    a = [1.0, 2.0, 3.5, 4.0]
    b = [0.5, 0.7, 1.1]
    w = results.welch(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert w["difference"] == pytest.approx(np.mean(a) - np.mean(b))
    assert w["p"] == pytest.approx(ref.pvalue) and w["statistic"] == pytest.approx(ref.statistic)
    ci = ref.confidence_interval(0.95)
    assert (w["ci_low"], w["ci_high"]) == (pytest.approx(ci.low), pytest.approx(ci.high))
    n, mean, _sd, lo, hi = results._describe(a)
    half = stats.t.ppf(0.975, 3) * np.std(a, ddof=1) / 2
    assert (n, lo, hi) == (4, pytest.approx(mean - half), pytest.approx(mean + half))


def _child_nice(q: Any) -> None:
    q.put(os.nice(0))


def _spawn_and_report(q: Any) -> None:
    p = mp.get_context("spawn").Process(target=_child_nice, args=(q,))
    p.start()
    p.join()


def test_a_study_session_process_runs_at_a_lower_os_priority_and_the_worker_does_not() -> None:
    q = mp.get_context("spawn").Queue()
    before = os.nice(0)
    execution.run_niced(lambda _sid: _spawn_and_report(q), 1, nice=3)
    assert q.get(timeout=60) == before + 3  # the session process inherits its thread's
    assert os.nice(0) == before  # the worker's own threads keep their priority


def test_the_cap_on_study_sessions_per_worker() -> None:
    assert execution._take_slot(2) and execution._take_slot(2)
    assert not execution._take_slot(2)
    execution._give_slot()
    assert execution._take_slot(2)
    execution._give_slot()
    execution._give_slot()
    assert execution.running_study_sessions() == 0


# ------------------------------------------------------------------ end to end


def run_study(data_dir: Path, **server: Any) -> tuple[dict[str, Any], str, dict[str, Any]]:
    """A fresh deployment: a researcher runs the small study to its end; its results."""
    srv = start_server(data_dir, extra_env={"REHAB_STUDY_SESSIONS_PER_WORKER": "2"}, **server)
    try:
        admin = srv.client()
        site = admin.post("/api/sites", json={"code": "RES", "name": "Research"}).json()
        r = admin.post(
            "/api/users",
            json={
                "email": "r@example.org",
                "password": "research-password-1",
                "role": "researcher",
                "site_id": site["id"],
            },
        )
        assert r.status_code == 201, r.text
        c = srv.client("r@example.org", "research-password-1")
        # one 2 s assisted trial per session (no unassisted tests: they are 8 trials more)
        body = study_body(outcomes=E2E_OUTCOMES)
        for arm in body["arms"]:
            arm["protocol"]["unassisted_tracking"] = False
        r = c.post("/api/studies", json=body)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]

        def done() -> dict[str, Any] | None:
            s: dict[str, Any] = c.get(f"/api/studies/{sid}").json()
            return s if s["status"] == "completed" else None

        study = wait_for(done, timeout=600, interval=1.0, what="the study to complete")
        out = c.get(f"/api/studies/{sid}/results").json()
        csv_text = c.get(f"/api/studies/{sid}/results.csv").text
        return study, csv_text, out
    finally:
        srv.stop()


def check_completed(study: dict[str, Any], out: dict[str, Any]) -> None:
    p = study["progress"]
    assert (p["sessions_done"], p["sessions_total"], p["sessions_active"]) == (12, 12, 0)
    assert p["rate_sessions_per_s"] > 0 and p["eta_s"] == 0.0
    assert all(x["sessions_done"] == 2 for x in study["patients"])
    assert out["complete"]
    base = {(s["arm"], s["outcome"]): s for s in out["summaries"] if s["session"] == 0}
    assert all(s["n"] == 3 and s["ci_low"] <= s["mean"] <= s["ci_high"] for s in base.values())
    diffs = [c for c in out["comparisons"] if c["measure"] == "last_session"]
    assert {c["outcome"] for c in diffs} == set(E2E_OUTCOMES)
    assert all(c["test"].startswith("Welch") and c["n_arm"] == 3 for c in diffs)


def test_a_small_study_runs_end_to_end_and_again_gives_the_same_tables(
    tmp_path: Path,
) -> None:
    # the two fresh deployments run side by side (the same seed, separate databases)
    with ThreadPoolExecutor(2) as pool:
        one = pool.submit(run_study, tmp_path / "one")
        two = pool.submit(run_study, tmp_path / "two")
        (first, csv1, out1), (_second, csv2, out2) = one.result(), two.result()
    check_completed(first, out1)
    rows = csv1.strip().splitlines()
    assert rows[0] == ",".join(results.CSV_COLUMNS)
    assert len(rows) == 1 + 6 * 3 * 3  # patients x (baseline + 2 sessions) x outcomes
    assert csv2 == csv1
    assert out2["summaries"] == out1["summaries"]
    assert out2["comparisons"] == out1["comparisons"]


def test_cli_study_run_gives_clear_messages_and_creates_the_study(
    app_client: TestClient, clinic: Clinic, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from backend.cli import main

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**study_body(), "n_patients": "six"}))
    assert main(["study", "run", str(bad), "--user", "researcher.a@example.org"]) == 2
    assert "n_patients" in capsys.readouterr().err
    good = tmp_path / "study.json"
    good.write_text(json.dumps(study_body()))
    assert main(["study", "run", str(good), "--user", "therapist.a@example.org"]) == 2
    assert "cannot run studies" in capsys.readouterr().err
    assert main(["study", "run", str(tmp_path / "none.json"), "--user", "x@example.org"]) == 2
    code = main(["study", "run", str(good), "--user", "researcher.a@example.org", "--no-wait"])
    assert code == 0
    sid = json.loads(capsys.readouterr().out)["study_id"]
    got = app_client.get(f"/api/studies/{sid}", headers=clinic.a.researcher).json()
    assert got["n_patients"] == 6 and got["progress"]["sessions_active"] == 6


def _finish(db: Any, session_id: int, values: list[tuple[str, str, float, float]]) -> None:
    """Complete a queued session as a worker would, with trials (label, block, rms, capacity)."""
    from datetime import UTC, datetime

    from backend.sessions import lifecycle
    from backend.sessions.models import Trial

    now = datetime.now(UTC)
    assert lifecycle.transition(db=db, session_id=session_id, event="claim", values={})
    assert lifecycle.transition(db=db, session_id=session_id, event="ready")
    for i, (label, block, rms, capacity) in enumerate(values):
        db.add(
            Trial(
                session_id=session_id,
                index=i,
                label=label,
                block=block,
                rms_error=rms,
                error_unit="rad",
                joint_rms_error={},
                metrics={"voluntary_capacity": capacity, "hand_rms_error_m": rms / 10},
                duration_s=1.0,
                started_at=now,
                ended_at=now,
                sample_schema={},
                samples=b"",
            )
        )
    db.commit()
    assert lifecycle.transition(db=db, session_id=session_id, event="complete")


def test_the_chain_and_the_outcome_table_from_stored_trials(
    app_client: TestClient, clinic: Clinic
) -> None:
    """Session k + 1 is created only when k completes (once, however many writers ask);
    baseline = session 1's start tests and first trial, session k = its end tests and last
    trial; the study completes when every chain is over."""
    from sqlalchemy import select

    from backend.db import get_sessionmaker
    from backend.studies.models import Study, StudySession

    body = study_body(n_patients=2, outcomes=["unassisted_error", "fmaue", "hand_rms_error_m"])
    sid = app_client.post("/api/studies", json=body, headers=clinic.a.researcher).json()["id"]
    with get_sessionmaker()() as db:
        study = db.get(Study, sid)
        assert study is not None
        links = list(db.scalars(select(StudySession).where(StudySession.study_id == sid)))
        assert [link.number for link in links] == [1, 1]
        assert service.advance(db=db, study_id=sid) == []  # nothing completed yet
        for j, link in enumerate(links):
            _finish(
                db,
                link.session_id,
                [
                    ("unassisted", "start", 0.4 + j, 0.5),
                    ("assisted", "assisted", 0.3, 0.55),
                    ("unassisted", "end", 0.2 + j, 0.6),
                ],
            )
        started = service.advance(db=db, study_id=sid)
        assert len(started) == 2 and service.advance(db=db, study_id=sid) == []  # once only
        for j, session_id in enumerate(started):
            _finish(
                db,
                session_id,
                [
                    ("unassisted", "start", 0.2 + j, 0.6),
                    ("assisted", "assisted", 0.25, 0.62),
                    ("unassisted", "end", 0.1 + j, 0.7),
                ],
            )
        assert service.advance(db=db, study_id=sid) == []
        db.refresh(study)
        assert study.status == "completed"
        rows = results.table(db=db, study=study)
    got = {(r.patient_number, r.session, r.outcome): r.value for r in rows}
    assert got[(1, 0, "unassisted_error")] == pytest.approx(0.4)  # session 1's start tests
    assert got[(1, 1, "unassisted_error")] == pytest.approx(0.2)  # its end tests
    assert got[(2, 2, "unassisted_error")] == pytest.approx(1.1)
    assert got[(1, 0, "hand_rms_error_m")] == pytest.approx(0.03)  # first assisted trial
    fma = [got[(1, k, "fmaue")] for k in (0, 1, 2)]
    # 4 + 60 c^1.2 with c = 0.5, 0.6, 0.7 (+-1 point of seeded noise)
    for value, c in zip(fma, (0.5, 0.6, 0.7), strict=True):
        assert abs(value - (4 + 60 * c**1.2)) <= 1.5
    assert len(rows) == 2 * 3 * 3
    out = app_client.get(f"/api/studies/{sid}/results", headers=clinic.a.researcher).json()
    assert out["complete"] and len(out["comparisons"]) == 3 * 2
    d = app_client.get(f"/api/studies/{sid}/data-dictionary.csv", headers=clinic.a.researcher)
    assert d.status_code == 200 and "unassisted_error" in d.text and "baseline" in d.text
    pdf = app_client.get(f"/api/studies/{sid}/report.pdf", headers=clinic.a.researcher)
    assert pdf.status_code == 200 and pdf.content.startswith(b"%PDF")
