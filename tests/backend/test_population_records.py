"""A simulated patient's virtual patient lives on its record: preset, seed and overrides."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from backend.patients.models import Patient
from backend.patients.service import virtual_patient
from sim.population import from_record
from tests.backend.clinic import Clinic, make_clinic


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def test_a_simulated_patient_keeps_its_draw(app_client: TestClient, clinic: Clinic) -> None:
    t = clinic.a.therapist
    body = {
        "code": "SIM-1",
        "affected_side": "left",
        "population_preset": "chronic_stroke",
        "population_seed": 12,
        "population_overrides": {"prognosis": "poor", "recoverable": 0.0},
    }
    p = app_client.post("/api/patients", json=body, headers=t)
    assert p.status_code == 201, p.text
    out = p.json()
    assert out["population_preset"] == "chronic_stroke"
    assert out["population_seed"] == 12
    assert out["population_overrides"] == {"prognosis": "poor", "recoverable": 0.0}
    r = app_client.patch(
        f"/api/patients/{out['id']}", json={"population_seed": 13}, headers=t
    ).json()
    assert r["population_seed"] == 13
    real = app_client.post(
        "/api/patients", json={"code": "REAL-1", "affected_side": "right"}, headers=t
    ).json()
    assert real["population_preset"] is None and real["population_seed"] is None


@pytest.mark.parametrize(
    "extra, field",
    [
        ({"population_preset": "chronic_stroke"}, "population_seed"),
        ({"population_seed": 3}, "population_preset"),
        ({"population_preset": "martian", "population_seed": 3}, "population_preset"),
        (
            {
                "population_preset": "unimpaired",
                "population_seed": 3,
                "population_overrides": {"x": 1},
            },
            "override",
        ),
        ({"population_preset": "unimpaired", "population_seed": -1}, "population_seed"),
    ],
)
def test_bad_population_fields_are_a_422(
    app_client: TestClient, clinic: Clinic, extra: dict, field: str
) -> None:
    body = {"code": "BAD", "affected_side": "left", **extra}
    r = app_client.post("/api/patients", json=body, headers=clinic.a.therapist)
    assert r.status_code == 422, r.text
    assert field in r.text


def test_a_bad_update_is_a_422_and_changes_nothing(app_client: TestClient, clinic: Clinic) -> None:
    t = clinic.a.therapist
    p = app_client.post(
        "/api/patients",
        json={
            "code": "SIM-2",
            "affected_side": "left",
            "population_preset": "unimpaired",
            "population_seed": 1,
        },
        headers=t,
    ).json()
    r = app_client.patch(
        f"/api/patients/{p['id']}", json={"population_overrides": {"impairment": 3}}, headers=t
    )
    assert r.status_code == 422, r.text
    again = app_client.get(f"/api/patients/{p['id']}", headers=t).json()
    assert again["population_overrides"] is None


def test_the_record_names_the_same_virtual_patient() -> None:
    patient = Patient(
        population_preset="chronic_stroke", population_seed=4, population_overrides={}
    )
    record = virtual_patient(patient)
    assert record == {"preset": "chronic_stroke", "seed": 4, "overrides": {}}
    a, b = from_record(record), from_record(record)
    assert a is not None and b is not None and a.as_dict() == b.as_dict()
    assert virtual_patient(Patient()) is None


def test_the_demo_draws_patients_who_recover_well_slowly_and_not_at_all() -> None:
    from backend.patients.schemas import check_population
    from backend.reports import demo

    prognoses = {p.prognosis for p in demo.PATIENTS}
    assert {"good", "slow", "poor"} <= prognoses
    for p in demo.PATIENTS:
        record = p.population
        check_population(record["preset"], record["seed"], record["overrides"])
        drawn = p.draw()
        assert drawn.preset == "chronic_stroke" and drawn.impairment == p.impairment
        assert drawn.prognosis == p.prognosis
    by_prognosis = {p.prognosis: p.draw().recoverable for p in demo.PATIENTS}
    assert by_prognosis["good"] > by_prognosis["slow"] > by_prognosis["poor"] == 0.0


def test_a_session_of_a_simulated_patient_runs_on_its_virtual_patient(
    app_client: TestClient, clinic: Clinic
) -> None:
    """The worker's station context carries the record's virtual patient (the plant), and
    a station built from it identifies its own model (identification error reported)."""
    from backend.db import get_sessionmaker
    from backend.identification.service import station_context
    from sim.kinds import get_kind
    from sim.patient import ArmAnthropometrics

    t = clinic.a.therapist
    body = {
        "code": "SIM-2",
        "affected_side": "left",
        "population_preset": "unimpaired",
        "population_seed": 4,
    }
    sim_patient = app_client.post("/api/patients", json=body, headers=t).json()
    real = app_client.post(
        "/api/patients", json={"code": "REAL-2", "affected_side": "left"}, headers=t
    ).json()
    with get_sessionmaker()() as db:
        ctx = station_context(db=db, patient_id=sim_patient["id"], kind="exo3d_fes")
        assert ctx["virtual_patient"] == {"preset": "unimpaired", "seed": 4, "overrides": {}}
        plain = station_context(db=db, patient_id=real["id"], kind="exo3d_fes")
        assert "virtual_patient" not in plain
    station = get_kind("exo3d_fes").build({"trials": 1}, ArmAnthropometrics(), context=ctx)
    assert station.virtual_patient is not None
    assert station.virtual_patient == from_record(ctx["virtual_patient"])
