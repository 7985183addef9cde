"""Research export: tidy CSVs a statistician loads with the data dictionary's types alone,
time series as .mat, safe variable names, per-patient date shifts that stay put."""

from __future__ import annotations

import csv
import io
import re
import zipfile
from datetime import UTC, date, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.backend import test_fhir
from tests.backend.test_fhir import Records

records = test_fhir.records  # the fixture: two sites, three patients of known history

pd = pytest.importorskip("pandas")
SAFE = re.compile(r"^[a-z][a-z0-9_]*$")


def _selection(r: Records, ids: list[int], *, pseudonymised: bool) -> tuple[bytes, bytes]:
    from backend.patients.models import Patient
    from backend.reports import research

    with r.sessionmaker() as s:
        sel = research.select_patients(
            s, [s.get(Patient, i) for i in ids], pseudonymised=pseudonymised
        )
        out = research.archive(s, sel), research.timeseries_mat(s, sel)
        s.commit()
    return out


def _load(archive: bytes) -> dict[str, Any]:
    """Every CSV of the archive, read with the dtypes the data dictionary gives, nothing else."""
    z = zipfile.ZipFile(io.BytesIO(archive))
    dictionary = list(csv.DictReader(io.StringIO(z.read("data_dictionary.csv").decode())))
    dtypes: dict[str, str] = {}
    dates: list[str] = []
    for row in dictionary:
        name, ftype = row["Variable / Field Name"], row["Field Type"]
        validation = row["Text Validation Type OR Show Slider Number"]
        choices = [
            c.split(",")[0].strip()
            for c in row["Choices, Calculations, OR Slider Labels"].split("|")
            if c
        ]
        if validation == "integer" or (ftype == "dropdown" and all(c.isdigit() for c in choices)):
            dtypes[name] = "Int64"
        elif validation == "number":
            dtypes[name] = "float64"
        elif validation in ("date_ymd", "datetime_seconds_ymd"):
            dates.append(name)
        else:
            dtypes[name] = "string"
    frames: dict[str, Any] = {"dictionary": dictionary}
    for name in z.namelist():
        if not name.endswith(".csv") or name == "data_dictionary.csv":
            continue
        text = z.read(name).decode()
        header = next(csv.reader(io.StringIO(text)))
        assert set(header) <= set(dtypes) | set(dates), set(header) - set(dtypes) - set(dates)
        frames[name.removesuffix(".csv")] = pd.read_csv(
            io.StringIO(text),
            dtype={c: dtypes[c] for c in header if c in dtypes},
            parse_dates=[c for c in header if c in dates],
            date_format="ISO8601",
        )
    return frames


def test_csvs_load_with_the_dictionary_types_and_match_the_records(records: Records) -> None:
    from sqlalchemy import select

    from backend.assessments.models import Assessment, AssessmentVersion
    from backend.reports.research import REDCAP_COLUMNS
    from backend.sessions.models import RehabSession, Trial
    from sim.kinds import get_kind

    archive, _ = _selection(records, [records.a1, records.a2], pseudonymised=False)
    z = zipfile.ZipFile(io.BytesIO(archive))
    assert sorted(z.namelist()) == [
        "README.txt",
        "assessments.csv",
        "data_dictionary.csv",
        "events.csv",
        "patients.csv",
        "sessions.csv",
        "trials.csv",
    ]
    header = next(csv.reader(io.StringIO(z.read("data_dictionary.csv").decode())))
    assert tuple(header) == REDCAP_COLUMNS
    f = _load(archive)
    names = [row["Variable / Field Name"] for row in f["dictionary"]]
    assert len(names) == len(set(names)) and all(SAFE.match(n) for n in names)
    assert max(len(n) for n in names) <= 32  # Stata's limit
    for key in ("patients", "sessions", "trials", "assessments", "events"):
        assert all(SAFE.match(c) for c in f[key].columns), key
    trials, sessions, assessments = f["trials"], f["sessions"], f["assessments"]
    assert len(trials) == 3 * 4 + 2 * 3 and len(sessions) == 5 and len(assessments) == 12
    assert trials["trial_index"].dtype == "Int64" and trials["rms_error"].dtype == "float64"
    assert str(sessions["started_at"].dtype).startswith("datetime64")
    assert str(assessments["assessed_on"].dtype).startswith("datetime64")
    # units from the kind's declarations, in the dictionary's field note
    notes = {r["Variable / Field Name"]: r["Field Note"] for r in f["dictionary"]}
    for q in get_kind("exo3d_fes").metrics:
        if f"m_{q.name}" in notes:
            assert notes[f"m_{q.name}"].startswith(f"unit: {q.unit}")
    assert notes["m_peak_pulse_width_us"].startswith("unit: us")
    assert notes["duration_s"] == "unit: s"
    with records.sessionmaker() as s:
        stored = {(t.session_id, t.index): t for t in s.scalars(select(Trial))}
        started = {r.id: r.started_at for r in s.scalars(select(RehabSession))}
        versions = {
            a.id: v
            for a, v in s.execute(
                select(Assessment, AssessmentVersion).join(
                    AssessmentVersion, AssessmentVersion.assessment_id == Assessment.id
                )
            )
        }
    for row in trials.itertuples(index=False):
        t = stored[(row.session_id, row.trial_index)]
        assert row.rms_error == t.rms_error  # exact
        assert row.m_peak_pulse_width_us == t.metrics["peak_pulse_width_us"]
        assert row.joint_rms_error_b == t.joint_rms_error["b"]
    for row in sessions.itertuples(index=False):
        assert row.started_at.to_pydatetime().replace(tzinfo=UTC) == started[row.session_id]
    for row in assessments.itertuples(index=False):
        v = versions[row.assessment_id]
        assert row.total == v.total
        prefix = f"{row.instrument}_"
        items = {
            c: getattr(row, c)
            for c in assessments.columns
            if c.startswith(prefix) and "_sub_" not in c
        }
        assert sorted(int(x) for x in items.values()) == sorted(v.items.values())
        other = "arat_" if row.instrument == "fmaue" else "fmaue_"
        assert all(pd.isna(getattr(row, c)) for c in assessments.columns if c.startswith(other))
    assert set(assessments["simulated"].dropna().unique()) == {0, 1}


def test_timeseries_mat_loads_in_scipy(records: Records) -> None:
    from scipy.io import loadmat

    _, mat = _selection(records, [records.a1], pseudonymised=False)
    m = loadmat(io.BytesIO(mat), simplify_cells=True)
    trials = m["trials"]
    assert len(trials) == 3 * 4 and m["date_shifted"] == 0
    first = trials[0]
    assert first["patient_code"] == "SYN-001" and first["station_kind"] == "exo3d_fes"
    assert set(first["samples"]) == {"t", "q_b", "q_ref_b"}
    assert first["units"] == {"t": "s", "q_b": "rad", "q_ref_b": "rad"}
    t = np.linspace(0.0, 5.0, 200)
    np.testing.assert_array_equal(first["samples"]["t"], t)
    np.testing.assert_array_equal(first["samples"]["q_b"], np.sin(t))


def test_pseudonymised_dates_shift_by_a_stored_offset_stable_per_patient(
    records: Records,
) -> None:
    from backend.patients.models import Patient
    from backend.reports.research import MAX_SHIFT_DAYS

    plain = _load(_selection(records, [records.a1, records.b1], pseudonymised=False)[0])
    one = _load(_selection(records, [records.a1, records.b1], pseudonymised=True)[0])
    two = _load(_selection(records, [records.b1, records.a1], pseudonymised=True)[0])
    with records.sessionmaker() as s:
        offsets = {i: s.get(Patient, i).export_date_shift_days for i in (records.a1, records.b1)}
    assert all(o is not None and 0 < abs(o) <= MAX_SHIFT_DAYS for o in offsets.values())
    for table, col in (("sessions", "started_at"), ("trials", "trial_started_at")):
        exact = plain[table].sort_values([col]).reset_index(drop=True)
        a = one[table].set_index(
            ["site_code", "session_id"] + (["trial_index"] if table == "trials" else [])
        )
        b = two[table].set_index(a.index.names)
        assert a[col].sort_index().equals(b[col].sort_index())  # stable across exports
        for row in exact.itertuples(index=False):
            site = row.site_code
            pid = records.a1 if site != "B" else records.b1
            keys = (site, row.session_id) + ((row.trial_index,) if table == "trials" else ())
            assert a.loc[keys, col] == getattr(row, col) + timedelta(days=offsets[pid])
    assert "birth_year" not in one["patients"] and "age_band" in one["patients"]
    assert "event_detail" not in one["events"]
    z = zipfile.ZipFile(io.BytesIO(_selection(records, [records.a1], pseudonymised=True)[0]))
    assert "SHIFTED" in z.read("README.txt").decode()


def test_safe_names() -> None:
    from backend.reports.research import safe_name

    assert safe_name("rms_error [rad]") == "rms_error_rad"
    assert safe_name("A.II.shoulder_retraction") == "a_ii_shoulder_retraction"
    assert safe_name("2nd") == "v_2nd" and safe_name("") == "v_"
    assert all(SAFE.match(safe_name(n)) for n in ("x-y", "__a", "Ω", "fit_natural_frequency_rad_s"))
    long = "fmaue_A.II.shoulder_adduction_internal_rotation"
    assert safe_name(long) == safe_name(long) and len(safe_name(long)) == 32
    assert safe_name(long).startswith("fmaue_a_ii_shoulder_add")
    assert safe_name(long) != safe_name(long.replace("internal", "external"))


def test_rehab_export_cli(
    records: Records, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from scipy.io import loadmat

    from backend.cli import main

    out = tmp_path / "out"
    assert main(["export", "--site", "B", "--format", "csv", "--out", str(out)]) == 0
    assert (out / "research-B.zip").is_file()
    argv = ["export", "--patient", "SYN-001", "--site", "default", "--format", "mat"]
    assert main([*argv, "--out", str(out)]) == 0
    assert (out / "timeseries-SYN-001.mat").is_file()
    assert (
        main(
            [
                "export",
                "--patient",
                "SYN-002",
                "--format",
                "mat",
                "--out",
                str(out),
                "--pseudonymise",
            ]
        )
        == 0
    )
    assert loadmat(str(out / "timeseries-SYN-002.mat"))["date_shifted"][0, 0] == 1
    assert main(["export", "--patient", "SYN-002", "--format", "fhir", "--out", str(out)]) == 0
    assert len(list(out.glob("fhir-*-SYN-002.json"))) == 1
    capsys.readouterr()
    assert main(["export", "--patient", "SYN-001", "--format", "csv", "--out", str(out)]) == 2
    assert "several sites" in capsys.readouterr().err
    assert main(["export", "--patient", "NOPE", "--format", "csv", "--out", str(out)]) == 2
    assert "no patient" in capsys.readouterr().err
    assert main(["export", "--format", "csv", "--out", str(out)]) == 2
    with pytest.raises(SystemExit) as bad:
        main(["export", "--site", "B", "--format", "xlsx", "--out", str(out)])
    assert bad.value.code == 2


@pytest.fixture
def database_url(tmp_path: Path) -> str:
    """SQLite only for the API test here (the export reads the same rows on both)."""
    return f"sqlite:///{tmp_path / 'rehab.db'}"


def test_api_research_exports_follow_access_and_pseudonymise_for_researchers(
    app_client: Any,
) -> None:
    from scipy.io import loadmat

    from backend import db as dbmod
    from backend.patients.models import Patient
    from tests.backend.clinic import make_clinic

    clinic = make_clinic(app_client)
    pid = clinic.a.patient["id"]
    url = f"/api/patients/{pid}/research.zip"
    mine = app_client.get(url, headers=clinic.a.therapist)
    assert mine.status_code == 200 and mine.headers["content-type"] == "application/zip"
    z = zipfile.ZipFile(io.BytesIO(mine.content))
    assert "exact" in z.read("README.txt").decode()
    assert "SECRET-A" in z.read("patients.csv").decode()
    assert "private note" not in "".join(z.read(n).decode() for n in z.namelist())
    other = app_client.get(url, headers=clinic.b.therapist)
    assert other.status_code == 404
    assert other.headers["content-type"] == "application/problem+json"
    first = _load(app_client.get(url, headers=clinic.a.researcher).content)
    again = _load(app_client.get(url, headers=clinic.researcher_ab).content)
    with dbmod.get_sessionmaker()() as s:
        row = s.get(Patient, pid)
        assert row is not None
        offset = row.export_date_shift_days
    assert offset is not None and offset != 0
    assert "birth_year" not in first["patients"] and "age_band" in first["patients"]
    assert first["assessments"]["assessed_on"].iloc[0].date().isoformat() == str(
        date(2026, 1, 5) + timedelta(days=offset)
    )
    assert first["assessments"]["assessed_on"].equals(again["assessments"]["assessed_on"])
    mat = app_client.get(f"/api/patients/{pid}/timeseries.mat", headers=clinic.a.researcher)
    assert mat.status_code == 200
    assert loadmat(io.BytesIO(mat.content))["date_shifted"][0, 0] == 1
    audit = app_client.get(
        "/api/audit", params={"action": "export", "limit": 50}, headers=clinic.admin
    ).json()["data"]
    formats = {(a["user_email"], a["new"]["format"], a["new"]["pseudonymised"]) for a in audit}
    assert ("researcher.a@example.org", "research.zip", True) in formats
    assert ("therapist.a@example.org", "research.zip", False) in formats
    assert ("researcher.a@example.org", "timeseries.mat", True) in formats
