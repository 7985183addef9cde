"""Exports: the PDF report, CSV, the FHIR Bundle and trial replays, with their access rules."""

from __future__ import annotations

import csv
import io
import json
import shutil
import subprocess
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.reports.csv_export import escape_cell, trials_csv
from backend.reports.pdf import fmt
from backend.reports.service import SessionSummary, TrialRow
from backend.reports.synthetic import known_error
from tests.conftest import require

PASSWORD = "reports-password-1"
SESSIONS, TRIALS = 4, 6


@dataclass
class World:
    client: TestClient
    patient_id: int
    code: str
    session_ids: list[int]
    replay_session_id: int
    therapist: dict[str, str]
    researcher: dict[str, str]
    other_site: dict[str, str]


def _login(client: TestClient, email: str) -> dict[str, str]:
    r = client.post("/api/auth/login", json={"email": email, "password": PASSWORD})
    assert r.status_code == 200, r.text
    client.cookies.clear()
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def _replay_session(db, patient_id: int) -> int:  # type: ignore[no-untyped-def]
    """A real exo3d_fes trial (run through the station) whose samples a replay rebuilds."""
    from backend.sessions.models import RehabSession, Trial
    from sim import samples as codec
    from sim.patient import ArmAnthropometrics
    from sim.protocol import Exo3dFesProtocol
    from sim.station import run_trial
    from sim.stations.exo3d_fes import Exo3dFesStation

    protocol = Exo3dFesProtocol(trials=1, movement_s=2.0, padding_s=0.5)
    station = Exo3dFesStation(protocol, ArmAnthropometrics(0.31, 0.26), 0)
    result, _ = run_trial(station, 0)
    now = datetime.now(UTC)
    row = RehabSession(
        patient_id=patient_id,
        kind="exo3d_fes",
        pacing="batch",
        protocol=protocol.model_dump(mode="json"),
        status="completed",
        error_unit="rad",
        trials_total=1,
        trials_done=1,
        created_at=now,
        started_at=now,
        finished_at=now,
    )
    db.add(row)
    db.flush()
    db.add(
        Trial(
            session_id=row.id,
            index=0,
            label=result.label,
            rms_error=result.rms_error,
            error_unit="rad",
            joint_rms_error=result.joint_rms_error,
            metrics=result.metrics,
            duration_s=result.duration_s,
            started_at=now,
            ended_at=now + timedelta(seconds=result.duration_s),
            sample_schema={k: list(v) for k, v in station.sample_schema.items()},
            samples=codec.encode(result.samples),
        )
    )
    db.commit()
    return row.id


@pytest.fixture
def world(app_client: TestClient) -> World:
    from sqlalchemy import select

    from backend import db as dbmod
    from backend.auth.service import create_user, default_site
    from backend.reports.synthetic import make_history
    from backend.sessions.models import RehabSession
    from backend.sites.models import Site

    with dbmod.get_sessionmaker()() as db:
        site = default_site(db=db)
        other = Site(code="OTHER", name="Other clinic")
        db.add(other)
        db.commit()
        for email, role, site_id in (
            ("t@a.example.org", "therapist", site.id),
            ("r@a.example.org", "researcher", site.id),
            ("t@b.example.org", "therapist", other.id),
        ):
            create_user(db=db, email=email, password=PASSWORD, role=role, site_id=site_id)
        patient = make_history(db, site_id=site.id, sessions=SESSIONS, trials=TRIALS)
        pid, code = patient.id, patient.code
        ids = list(
            db.scalars(
                select(RehabSession.id)
                .where(RehabSession.patient_id == pid)
                .order_by(RehabSession.created_at)
            )
        )
        replay_id = _replay_session(db, pid)
    return World(
        client=app_client,  # type: ignore[arg-type]
        patient_id=pid,
        code=code,
        session_ids=ids,
        replay_session_id=replay_id,
        therapist=_login(app_client, "t@a.example.org"),  # type: ignore[arg-type]
        researcher=_login(app_client, "r@a.example.org"),  # type: ignore[arg-type]
        other_site=_login(app_client, "t@b.example.org"),  # type: ignore[arg-type]
    )


def _routes(w: World) -> list[str]:
    p, s, r = w.patient_id, w.session_ids[0], w.replay_session_id
    return [
        f"/api/patients/{p}/report.pdf",
        f"/api/patients/{p}/trials.csv",
        f"/api/patients/{p}/fhir",
        f"/api/sessions/{s}/trials.csv",
        f"/api/sessions/{s}/trials/0/samples.csv",
        f"/api/sessions/{r}/trials/0/replay/",
        f"/api/sessions/{r}/trials/0/replay/recording.viser",
        f"/api/sessions/{r}/trials/0/replay.html",
    ]


def _pdf_text(data: bytes) -> str:
    from pypdf import PdfReader

    return "\n".join(page.extract_text() for page in PdfReader(io.BytesIO(data)).pages)


def test_report_pdf_holds_the_known_totals_changes_and_errors(world: World) -> None:
    r = world.client.get(f"/api/patients/{world.patient_id}/report.pdf", headers=world.therapist)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/pdf"
    assert r.content.startswith(b"%PDF")
    text = _pdf_text(r.content)
    assert f"Progress report: patient {world.code}" in text
    for total in ("20 / 66", "26 / 66", "32 / 66", "10 / 57", "14 / 57", "19 / 57"):
        assert total in text
    assert "+6" in text and "+12" in text and "+4" in text and "+9" in text  # change
    assert "simulated" in text
    assert "Adherence" in text
    # per session: the assisted error of the first and the last trial, as stored
    for s in range(SESSIONS):
        assert fmt(known_error(s, 0)) in text
        assert fmt(known_error(s, TRIALS - 1)) in text
    assert "pulse_width_clipped" in text  # the safety event of session 4
    # session 2: mean pulse width (101 + 81) / 2 = 91 us, peak 201 us
    assert "Mean PW (us)" in text and "\n2\n91\n201\n" in text
    # the identification error per session, under its declared label
    assert "Model identification" in text and "exo3d_fes" in text
    ident = text[text.index("Model identification") :]
    for s in range(SESSIONS):
        assert f"\n{s + 1}\n{fmt(2.5 + s)}\n" in ident


def test_report_pages_render_with_their_plots(world: World, tmp_path: Path) -> None:
    require("poppler", shutil.which("pdftoppm") is not None, "pdftoppm is not installed")
    r = world.client.get(f"/api/patients/{world.patient_id}/report.pdf", headers=world.therapist)
    path = tmp_path / "report.pdf"
    path.write_bytes(r.content)
    images = subprocess.run(
        ["pdfimages", "-list", str(path)], capture_output=True, text=True, check=True
    ).stdout.splitlines()[2:]
    assert len(images) >= 5  # FMA-UE, ARAT, error, stimulation, convergence plots
    subprocess.run(["pdftoppm", "-r", "40", "-png", str(path), str(tmp_path / "p")], check=True)
    pages = sorted(tmp_path.glob("p-*.png"))
    assert len(pages) >= 3
    from PIL import Image

    for page in pages:
        with Image.open(page) as im:
            colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
            assert colours is not None and len(colours) > 50  # not a blank page


def test_report_date_range_keeps_only_the_sessions_inside(world: World) -> None:
    r = world.client.get(
        f"/api/patients/{world.patient_id}/report.pdf",
        params={"since": "2026-09-03", "until": "2026-09-05"},
        headers=world.therapist,
    )
    text = _pdf_text(r.content)
    assert fmt(known_error(1, 0)) in text and fmt(known_error(2, 0)) in text
    assert fmt(known_error(0, 0)) not in text and fmt(known_error(3, 0)) not in text
    bad = world.client.get(
        f"/api/patients/{world.patient_id}/report.pdf",
        params={"since": "2026-09-05", "until": "2026-09-03"},
        headers=world.therapist,
    )
    assert bad.status_code == 422


def test_fhir_bundle_validates_and_round_trips_the_item_scores(world: World) -> None:
    from fhir.resources.R4B.bundle import Bundle
    from sqlalchemy import select

    from backend import db as dbmod
    from backend.assessments.models import Assessment, AssessmentVersion

    r = world.client.get(f"/api/patients/{world.patient_id}/fhir", headers=world.therapist)
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/fhir+json")
    raw = r.json()
    bundle = Bundle.model_validate(raw)
    assert bundle.type == "transaction"  # (the Bundle itself: tests/backend/test_fhir.py)
    by_type: dict[str, list[dict]] = {}  # type: ignore[type-arg]
    for e in raw["entry"]:
        by_type.setdefault(e["resource"]["resourceType"], []).append(e["resource"])
    patient = by_type["Patient"][0]
    assert "name" not in patient and patient["identifier"][0]["value"] == world.code
    assert patient["birthDate"] == "1961"
    assert len(by_type["Procedure"]) == SESSIONS + 1
    assert {q["url"].rsplit("/", 1)[1] for q in by_type["Questionnaire"]} == {"fmaue", "arat"}
    with dbmod.get_sessionmaker()() as db:
        stored = {
            (a.id, v.version): v
            for a, v in db.execute(
                select(Assessment, AssessmentVersion).join(
                    AssessmentVersion, AssessmentVersion.assessment_id == Assessment.id
                )
            )
        }
    assert len(by_type["QuestionnaireResponse"]) == len(stored) == 6
    for qr in by_type["QuestionnaireResponse"]:
        _, aid, version = qr["identifier"]["value"].split(":")
        version = version.removeprefix("v")
        v = stored[(int(aid), int(version))]
        answers = {
            item["linkId"]: item["answer"][0]["valueInteger"]
            for group in qr["item"]
            for item in group["item"]
        }
        assert answers == v.items
        totals = [
            o
            for o in by_type["Observation"]
            if o["identifier"][0]["value"].endswith(
                f":{aid}:v{version}:{o['code']['coding'][0]['code']}"
            )
            and o["code"]["coding"][0]["code"].endswith("total")
        ]
        assert [o["valueInteger"] for o in totals] == [v.total]
        assert totals[0]["bodySite"]["coding"][0] == {  # a body structure; laterality in
            "system": "http://snomed.info/sct",  # the BodyStructure it points at
            "code": "53120007",
            "display": "Upper limb structure (body structure)",
        }
        assert ("meta" in qr) == v.assessor.startswith("simulated")
    # per assessment: one total and one observation per subtotal (FMA-UE 4, ARAT 4)
    scores = [
        o for o in by_type["Observation"] if o["category"][0]["coding"][0]["code"] == "survey"
    ]
    assert len(scores) == 6 * 5
    assert len(by_type["Observation"]) - len(scores) == SESSIONS * TRIALS + 1  # one per trial


def test_researcher_exports_are_pseudonymised_and_audited(world: World) -> None:
    r = world.client.get(f"/api/patients/{world.patient_id}/fhir", headers=world.researcher)
    assert r.status_code == 200
    patient = next(
        e["resource"] for e in r.json()["entry"] if e["resource"]["resourceType"] == "Patient"
    )
    assert "birthDate" not in patient and "name" not in patient
    pdf = world.client.get(f"/api/patients/{world.patient_id}/report.pdf", headers=world.researcher)
    text = _pdf_text(pdf.content)
    assert "60-64 years" in text or "65-69 years" in text  # an age band, not the age
    assert "pseudonymised export" in text
    admin = world.client.post(
        "/api/auth/login", json={"email": "admin@example.org", "password": "admin-password-123"}
    ).json()["access_token"]
    world.client.cookies.clear()
    audit = world.client.get(
        "/api/audit",
        params={"action": "export", "limit": 50},
        headers={"Authorization": f"Bearer {admin}"},
    ).json()["data"]
    mine = [a for a in audit if a["user_email"] == "r@a.example.org"]
    assert {a["new"]["format"] for a in mine} == {"fhir", "report.pdf"}
    assert all(a["new"]["pseudonymised"] is True for a in mine)
    assert all(a["object_id"] == str(world.patient_id) for a in mine)


def test_trials_csv_round_trips_every_number_and_loads_in_pandas(world: World) -> None:
    import pandas as pd
    from sqlalchemy import select

    from backend import db as dbmod
    from backend.sessions.models import Trial

    r = world.client.get(f"/api/patients/{world.patient_id}/trials.csv", headers=world.therapist)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    df = pd.read_csv(io.StringIO(r.text))
    assert len(df) == SESSIONS * TRIALS + 1
    assert "rms_error [rad]" in df.columns and "peak_pulse_width_us [us]" in df.columns
    assert "duration_s [s]" in df.columns and "ilc_updated [1]" in df.columns
    assert df["session_id"].dtype.kind == "i" and df["trial_index"].dtype.kind == "i"
    assert df["rms_error [rad]"].dtype.kind == "f"
    assert pd.api.types.is_string_dtype(df["label"])
    with dbmod.get_sessionmaker()() as db:
        trials = {(t.session_id, t.index): t for t in db.scalars(select(Trial))}
    for row in df.itertuples(index=False):
        t = trials[(row.session_id, row.trial_index)]
        assert row[df.columns.get_loc("rms_error [rad]")] == t.rms_error  # exact
        assert row[df.columns.get_loc("joint_rms_error_b [rad]")] == t.joint_rms_error["b"]
        assert (
            row[df.columns.get_loc("peak_pulse_width_us [us]")] == t.metrics["peak_pulse_width_us"]
        )
    one = world.client.get(
        f"/api/sessions/{world.session_ids[1]}/trials.csv", headers=world.therapist
    )
    rows = list(csv.DictReader(io.StringIO(one.text)))
    assert len(rows) == TRIALS and float(rows[0]["rms_error [rad]"]) == known_error(1, 0)
    # numbered as in the patient's whole history (the second session)
    assert {(r["session_id"], r["session_number"]) for r in rows} == {
        (str(world.session_ids[1]), "2")
    }


def test_samples_csv_has_the_documented_columns_and_exact_values(world: World) -> None:
    import pandas as pd

    from backend import db as dbmod
    from backend.sessions.service import get_trial_or_raise
    from sim import samples as codec

    sid = world.replay_session_id
    r = world.client.get(f"/api/sessions/{sid}/trials/0/samples.csv", headers=world.therapist)
    assert r.status_code == 200
    df = pd.read_csv(io.StringIO(r.text))
    with dbmod.get_sessionmaker()() as db:
        trial = get_trial_or_raise(db=db, session_id=sid, index=0)
        columns = codec.decode(trial.samples)
        schema = trial.sample_schema
    assert list(df.columns) == [f"{n} [{schema[n][0]}]" for n in schema]
    assert "q_b [rad]" in df.columns and "pw_triceps_us [us]" in df.columns
    for name, values in columns.items():
        np.testing.assert_array_equal(df[f"{name} [{schema[name][0]}]"].to_numpy(), values)


def test_csv_cells_that_would_run_as_formulas_are_escaped() -> None:
    assert escape_cell("=1+2") == "'=1+2"
    for bad in ("+SUM(A1)", "-2+3", "@cmd", "\tx", "\rx"):
        assert escape_cell(bad).startswith("'")
    assert escape_cell("DEMO-01") == "DEMO-01"
    now = datetime.now(UTC)
    trial = TrialRow(1, 0, "@evil", "assisted", "", -0.5, "rad", {}, {"x_m": -1.0}, 1.0, now, now)
    summary = SessionSummary(1, 7, "=kind", "completed", {}, now, now, now, 1, "rad", [trial], [])
    text = trials_csv(patient_code="=HYPERLINK(1)", sessions=[summary])
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[1][0] == "'=HYPERLINK(1)" and rows[1][3] == "'=kind" and rows[1][5] == "'@evil"
    assert rows[1][9] == "-0.5" and rows[1][-1] == "-1.0"  # numbers stay numbers


def test_replay_recording_is_built_cached_and_served_with_the_client_page(
    world: World,
) -> None:
    from backend.config import get_settings

    base = f"/api/sessions/{world.replay_session_id}/trials/0/replay"
    page = world.client.get(base + "/", headers=world.therapist)
    assert page.status_code == 200 and "<html" in page.text.lower()
    rec = world.client.get(base + "/recording.viser", headers=world.therapist)
    assert rec.status_code == 200 and len(rec.content) > 1000
    cached = list((get_settings().data_dir / "replays").glob("trial-*.viser"))
    assert len(cached) == 1 and cached[0].read_bytes() == rec.content
    again = world.client.get(base + "/recording.viser", headers=world.therapist)
    assert again.content == rec.content
    html = world.client.get(base + ".html", headers=world.therapist)
    assert html.status_code == 200 and "__VISER_EMBED_DATA__" in html.text
    assert html.headers["content-disposition"].startswith("attachment")
    synthetic = world.client.get(
        f"/api/sessions/{world.session_ids[0]}/trials/0/replay/recording.viser",
        headers=world.therapist,
    )
    assert synthetic.status_code == 409  # its samples lack the joint columns


def test_every_export_route_needs_a_login_and_hides_other_sites(world: World) -> None:
    for route in _routes(world):
        world.client.cookies.clear()
        assert world.client.get(route).status_code == 401, route
        other = world.client.get(route, headers=world.other_site)
        assert other.status_code == 404, route
        assert "not found" in json.dumps(other.json())
        ok = world.client.get(route, headers=world.researcher)
        assert ok.status_code == 200, (route, ok.text)
    missing = world.client.get("/api/patients/999999/report.pdf", headers=world.therapist)
    assert missing.status_code == 404
    no_trial = world.client.get(
        f"/api/sessions/{world.session_ids[0]}/trials/99/samples.csv", headers=world.therapist
    )
    assert no_trial.status_code == 404


def test_demo_builds_accounts_a_programme_of_real_trials_and_simulated_assessments(
    app_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sqlalchemy import func, select

    from backend import db as dbmod
    from backend.assessments.models import Assessment, AssessmentVersion
    from backend.patients.models import Patient
    from backend.reports import demo
    from backend.sessions.models import RehabSession, Trial

    monkeypatch.setitem(demo.DEMO_PROTOCOL, "trials", 2)  # keep the test short
    out = io.StringIO()
    with dbmod.get_sessionmaker()() as db:
        creds = demo.run_demo(db=db, out=out, patients=1)
        with pytest.raises(ValueError, match="exists already"):
            demo.run_demo(db=db, out=io.StringIO(), patients=1)
    assert set(creds) == {"therapist@demo.example.org", "researcher@demo.example.org"}
    assert "18/18 sessions" in out.getvalue()  # the progress bar reached the end
    for email, password in creds.items():
        r = app_client.post("/api/auth/login", json={"email": email, "password": password})
        assert r.status_code == 200, r.text
    with dbmod.get_sessionmaker()() as db:
        patient = db.scalar(select(Patient).where(Patient.code == "DEMO-01"))
        assert patient is not None
        sessions = list(
            db.scalars(select(RehabSession).where(RehabSession.patient_id == patient.id))
        )
        assert len(sessions) == demo.SESSIONS
        assert {s.status for s in sessions} == {"completed"} and {s.pacing for s in sessions} == {
            "batch"
        }
        trials = list(db.scalars(select(Trial).where(Trial.session_id == sessions[0].id)))
        assert len(trials) == sessions[0].trials_total >= 2
        assert all(len(t.samples) > 1000 and t.rms_error > 0 for t in trials)  # real samples
        versions = list(
            db.scalars(
                select(AssessmentVersion)
                .join(Assessment, Assessment.id == AssessmentVersion.assessment_id)
                .where(Assessment.patient_id == patient.id)
            )
        )
        assert (
            sorted(v.phase for v in versions)
            == ["baseline"] * 2 + ["discharge"] * 2 + ["interim"] * 2
        )
        assert all(v.assessor == demo.SIMULATED and "[simulated]" in v.notes for v in versions)
        # rehab outcomes: the programme's change by its stated definitions, recomputed here
        # from the raw trial rows (mean over the first/last WINDOW sessions of each
        # session's mean unassisted error) and the FMA-UE change from the versions
        from backend.reports.outcomes import WINDOW, site_outcomes

        ordered = sorted(sessions, key=lambda s: (s.created_at, s.id))

        def unassisted(sid: int) -> float:
            rows = db.scalars(
                select(Trial.rms_error).where(Trial.session_id == sid, Trial.label == "unassisted")
            ).all()
            return sum(rows) / len(rows)

        first = sum(unassisted(s.id) for s in ordered[:WINDOW]) / WINDOW
        last = sum(unassisted(s.id) for s in ordered[-WINDOW:]) / WINDOW
        result = site_outcomes(db=db, site_code="DEMO")
        (row,) = result["patients"]
        assert row["code"] == "DEMO-01" and row["sessions"] == demo.SESSIONS
        assert row["unassisted_change_pct"] == pytest.approx(100 * (last - first) / first)
        fma = dict(
            db.execute(
                select(AssessmentVersion.phase, AssessmentVersion.total)
                .join(Assessment, Assessment.id == AssessmentVersion.assessment_id)
                .where(Assessment.patient_id == patient.id, Assessment.instrument == "fmaue")
            ).all()
        )
        assert row["fma_change"] == fma["discharge"] - fma["baseline"]
        assert row["prognosis"] == "good" and row["verdict"]
        assert result["correlation_fma_change_vs_unassisted_fall"]["n"] == 1
        assert (
            db.scalar(
                select(func.count()).select_from(Patient).where(Patient.site_id == patient.site_id)
            )
            == 1
        )


@pytest.mark.parametrize("numbers", [[1], [1, 2], [3, 7, 12]])
def test_report_session_axis_has_whole_session_numbers_only(numbers: list[int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from backend.reports import pdf

    fig, ax = plt.subplots()
    ax.plot(numbers, [0.05] * len(numbers), "o")
    pdf._session_axis(ax, numbers)
    fig.canvas.draw()
    lo, hi = ax.get_xlim()
    shown = [t for t in ax.get_xticks() if lo <= t <= hi]
    plt.close(fig)
    assert shown and all(float(t).is_integer() for t in shown)
    assert min(numbers) in shown or len(numbers) > 2
