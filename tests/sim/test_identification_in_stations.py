"""Controllers use only the model identified from the session's own data (tracker #14)."""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.population import draw
from sim.protocol import Exo3dFesProtocol, PlanarFesProtocol
from sim.station import run_trial
from sim.stations.exo3d_fes import Exo3dFesStation
from sim.stations.planar_fes import PlanarFesStation

#: patient B differs from A only in hidden muscle parameters
HIDDEN = {
    "triceps": {"peak_torque_nm": 4.0, "natural_frequency_rad_s": 12.0, "threshold_us": 60.0},
    "deltoid": {"peak_torque_nm": 8.0, "steepness": 11.0},
}


def _exo(overrides: dict[str, Any], context: dict[str, Any] | None = None) -> Exo3dFesStation:
    patient = draw("unimpaired", 3, overrides)
    ctx = {"virtual_patient": patient.record(), **(context or {})}
    protocol = Exo3dFesProtocol(trials=2, movement_s=2.0, padding_s=0.5, impairment=1.0, seed=1)
    return Exo3dFesStation(protocol, patient.arm(), 1, context=ctx)


def test_exo3d_same_identification_data_gives_identical_controllers() -> None:
    a = _exo({})
    recordings = {n: r.as_dict() for n, r in a.identification_recordings.items()}
    b = _exo(HIDDEN, {"identification_recordings": recordings})
    assert b._true_params != a._true_params  # the plants differ
    assert b.identified == a.identified
    assert b.id_triceps.params() == a.id_triceps.params()
    assert b.id_deltoid.params() == a.id_deltoid.params()
    # the same patient identified from its own data: the controller follows the patient
    own = _exo(HIDDEN)
    assert own.identified["triceps"] != a.identified["triceps"]
    assert own.identified["triceps"]["peak_torque_nm"] < a.identified["triceps"]["peak_torque_nm"]
    assert own.identified["triceps"]["natural_frequency_rad_s"] > 8.0


def test_exo3d_reports_its_identification_error_every_trial() -> None:
    station = _exo({})
    result, _ = run_trial(station, 0)
    for muscle in ("deltoid", "triceps"):
        assert result.metrics[f"id_vaf_{muscle}_percent"] > 80.0
        assert 0.0 < result.metrics[f"id_irc_error_{muscle}_percent"] < 40.0
    assert result.metrics["id_failed"] == 0.0


def test_exo3d_identification_failure_is_an_event_not_an_exception() -> None:
    station = _exo({"triceps": {"peak_torque_nm": 0.01}})
    result, events = run_trial(station, 0)
    assert "identification_failure" in {e.cause for e in events}
    assert result.metrics["id_failed"] == 1.0
    assert np.isfinite(result.rms_error)


def _planar(overrides: dict[str, Any], context: dict[str, Any] | None = None) -> PlanarFesStation:
    patient = draw("unimpaired", 5, overrides)
    ctx = {"virtual_patient": patient.record(), **(context or {})}
    protocol = PlanarFesProtocol(
        trials=1,
        tasks=[{"angle_deg": 20, "speed": "fast"}],
        identification="always" if context is None else "never",
        unassisted_tracking=False,
        seed=2,
    )
    return PlanarFesStation(protocol, patient.arm(), 2, context=ctx)


def test_planar_fes_controllers_come_from_the_identified_model_alone() -> None:
    a = _planar({})
    result, _ = run_trial(a, 0)
    assert result.metrics["id_irc_error_triceps_percent"] > 0.0
    model = a.identified_model
    assert model is not None
    stored = {"muscle_model": {"params": model["params"], "age_days": 0.0}}
    b = _planar(HIDDEN, stored)
    a_again = _planar({}, stored)
    assert b.patient.true_params != a_again.patient.true_params
    assert b.muscle_params == a_again.muscle_params
    assert np.array_equal(b.nominal_plant.at(0)[0], a_again.nominal_plant.at(0)[0])
    own = _planar(HIDDEN)
    run_trial(own, 0)
    assert own.muscle_params != a.muscle_params


def test_recovery_changes_the_next_sessions_patient() -> None:
    patient = draw("chronic_stroke", 0, {"prognosis": "good", "recoverable": 0.9})
    protocol = Exo3dFesProtocol(trials=3, movement_s=2.0, padding_s=0.5, seed=0)
    ctx: dict[str, Any] = {"virtual_patient": patient.record()}
    first = Exo3dFesStation(protocol, patient.arm(), 0, context=ctx)
    for i in range(3):
        run_trial(first, i)
    state = first.recovery_state
    assert state is not None and state["trials"] == 3 and state["slow"] != 0.0
    second = Exo3dFesStation(protocol, patient.arm(), 0, context={**ctx, "recovery": state})
    assert second.recovery.sessions == 1
    assert second.voluntary_capacity != first.voluntary_capacity


def test_newton_runs_on_a_patient_whose_delay_is_longer_than_a_period() -> None:
    slow = {"deltoid": {"delay_s": 0.03}, "triceps": {"delay_s": 0.03}}
    patient = draw("unimpaired", 6, slow)
    protocol = Exo3dFesProtocol(
        trials=2, movement_s=2.0, padding_s=0.5, impairment=1.0, algorithm="newton", seed=0
    )
    station = Exo3dFesStation(
        protocol, patient.arm(), 0, context={"virtual_patient": patient.record()}
    )
    assert all(p["delay_s"] < 0.025 for p in station.identified.values())
    for i in range(2):
        result, _ = run_trial(station, i)
        assert np.isfinite(result.rms_error)
