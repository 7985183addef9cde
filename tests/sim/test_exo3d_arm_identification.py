"""exo3d_fes: the controllers' arm comes from the session's own arm test (tracker #14).

The arm test is static holds (gravity, relaxed elbow tone) and a slow excitation
(inertia) on the robot, fitted by least squares (:func:`sim.identify.fit_arm`). A
patient whose identified model asks for more than the 300 us limit gets a named
``saturation`` event and metrics, never an exception.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim.identify import ArmRecording, arm_excitation, fit_arm, record_arm
from sim.patient import ArmAnthropometrics
from sim.plants.arm5 import ArmDynamics, build_arm5
from sim.population import draw
from sim.protocol import Exo3dFesProtocol
from sim.station import run_trial
from sim.stations.exo3d_fes import Exo3dFesStation

#: patient B differs from A only in hidden plant parameters: a heavier arm, other muscles,
#: and it helps a little (so it reaches further in the workspace test)
HIDDEN: dict[str, Any] = {
    "mass_kg": 90.0,
    "participation": 0.5,
    "triceps": {"peak_torque_nm": 4.0, "natural_frequency_rad_s": 12.0, "threshold_us": 60.0},
    "deltoid": {"peak_torque_nm": 8.0, "steepness": 11.0},
}


def _exo(
    overrides: dict[str, Any], context: dict[str, Any] | None = None, **protocol: Any
) -> Exo3dFesStation:
    patient = draw("unimpaired", 3, overrides)
    ctx = {"virtual_patient": patient.record(), **(context or {})}
    settings: dict[str, Any] = {"trials": 2, "movement_s": 2.0, "padding_s": 0.5, "seed": 1}
    return Exo3dFesStation(
        Exo3dFesProtocol(**{**settings, **protocol}), patient.arm(), 1, context=ctx
    )


@pytest.fixture(scope="module")
def patient_a() -> Exo3dFesStation:
    return _exo({})


def test_the_same_identification_data_gives_identical_controllers(
    patient_a: Exo3dFesStation,
) -> None:
    a = patient_a
    assert draw("unimpaired", 3).mass_kg < 80.0  # B's arm is heavier than A's
    b = _exo(HIDDEN, {"identification_recordings": a.identification_data()})
    # the plants differ: arm masses, muscles
    assert b.true_dynamics.masses[1] > 1.1 * a.true_dynamics.masses[1]
    assert b._true_params != a._true_params
    assert b.effort_impairment < a.effort_impairment
    # the controllers are the same, to the bit
    assert b.identified == a.identified
    assert b.identified_dynamics == a.identified_dynamics
    assert b.identified_axis_tilt == a.identified_axis_tilt
    for field in ("body_mass", "body_inertia", "body_ipos", "body_gravcomp", "jnt_axis"):
        assert np.array_equal(getattr(b.control_model, field), getattr(a.control_model, field))
    assert b.reach_capacity == a.reach_capacity
    assert np.array_equal(b.assisted_reference.q, a.assisted_reference.q)
    assert np.array_equal(b._assisted_gravity, a._assisted_gravity)
    assert np.array_equal(b.closed_loop_model().drive, a.closed_loop_model().drive)
    # while the patient's own effort follows its own (true) arm
    assert not np.array_equal(b._gravity_ref, a._gravity_ref)


def test_the_same_patient_from_its_own_data_gets_a_controller_that_follows_it(
    patient_a: Exo3dFesStation,
) -> None:
    a = patient_a
    own = _exo(HIDDEN)
    ratio = np.array(own.identified_dynamics.masses) / np.array(a.identified_dynamics.masses)
    true_ratio = np.array(own.true_dynamics.masses) / np.array(a.true_dynamics.masses)
    # 90 kg against A's: every segment heavier, close to the true ratio
    assert np.all(ratio > 1.05)
    assert np.allclose(ratio, true_ratio, rtol=0.15)
    h_own = np.array(own.identified_dynamics.first_moments(own.arm))
    h_a = np.array(a.identified_dynamics.first_moments(a.arm))
    assert np.all(h_own > 1.1 * h_a)
    assert not np.array_equal(own._assisted_gravity, a._assisted_gravity)
    # it helps, so its own workspace test gives it a larger workspace
    assert own.reach_capacity != a.reach_capacity


def test_the_arm_identification_error_is_in_every_trials_metrics(
    patient_a: Exo3dFesStation,
) -> None:
    result, events = run_trial(patient_a, 0)
    m = result.metrics
    assert m["id_arm_vaf_percent"] > 95.0
    # the fit's form (tables' COM and gyration fractions) is not the plant's: errors
    # are not zero, but small
    assert 0.0 < m["id_arm_gravity_error_percent"] < 5.0
    assert 0.0 < m["id_arm_inertia_error_percent"] < 15.0
    assert abs(m["id_arm_tone_error_nm_per_rad"]) < 0.2
    assert m["id_failed"] == 0.0
    assert "identification_failure" not in {e.cause for e in events}
    assert 0.0 <= m["saturated_share"] <= 1.0


def test_fit_arm_recovers_a_perturbed_arm_and_sees_no_body_mass() -> None:
    arm = ArmAnthropometrics()
    true = ArmDynamics.from_anthropometrics(arm).perturbed(
        np.random.default_rng(4), 0.12, 0.06, 0.1
    )
    plant = build_arm5(arm, 0.5, dynamics=true)

    def tone(q: Any, qd: Any, dt: float) -> Any:
        out = np.zeros(5)
        out[4] = 1.5 * (2.1 - q[4])
        return out

    rec = record_arm(
        plant,
        arm_excitation(30.0, 0.025, 4),
        0.025,
        patient_torque=tone,
        angle_noise_rad=0.001,
        torque_noise_nm=0.03,
        rng=np.random.default_rng(5),
    )
    fit = fit_arm(rec, arm, 0.5)
    assert fit.gravity_identified
    assert np.allclose(fit.first_moments_kgm, true.first_moments(arm), rtol=0.03)
    assert fit.tone_nm_per_rad == pytest.approx(1.5, abs=0.1)
    assert fit.tone_rest_rad == pytest.approx(2.1, abs=0.1)
    # the fit uses the lengths only: another body mass, the same fit
    heavier = ArmAnthropometrics(mass_kg=110.0)
    again = fit_arm(ArmRecording.from_dict(rec.as_dict()), heavier, 0.5)
    assert again.masses_kg == fit.masses_kg


def test_full_spring_support_leaves_gravity_to_the_excitation() -> None:
    arm = ArmAnthropometrics()
    plant = build_arm5(arm, 1.0)
    rec = record_arm(
        plant,
        arm_excitation(30.0, 0.025, 0),
        0.025,
        patient_torque=lambda q, qd, dt: np.zeros(5),
        angle_noise_rad=0.001,
        torque_noise_nm=0.03,
        rng=np.random.default_rng(0),
    )
    fit = fit_arm(rec, arm, 1.0)
    assert not fit.gravity_identified
    assert np.all(np.array(fit.masses_kg) > 0.0)


def test_a_bad_arm_recording_is_an_identification_failure_not_an_exception(
    patient_a: Exo3dFesStation,
) -> None:
    data = patient_a.identification_data()
    arm = dict(data["arm"])
    rng = np.random.default_rng(0)
    arm["torque_nm"] = (5.0 * rng.standard_normal(np.shape(arm["torque_nm"]))).tolist()
    station = _exo({}, {"identification_recordings": {**data, "arm": arm}})
    result, events = run_trial(station, 0)
    causes = [e.cause for e in events]
    assert "identification_failure" in causes
    assert any(e.detail.startswith("arm:") for e in events)
    assert result.metrics["id_failed"] == 1.0
    assert station.identified_dynamics == ArmDynamics.from_anthropometrics(station.arm)
    assert np.isfinite(result.rms_error)


def test_a_model_above_the_300_us_limit_is_a_saturation_event_not_a_value_error() -> None:
    # every patient's muscle models are fitted now, and the fit keeps saturation at most
    # 300 us itself (a legacy patient's true x spread landed above it and raised
    # ValueError before); a model from anywhere else above 300 us is capped with an event
    station = _exo({"deltoid": {"saturation_us": 300.0, "threshold_us": 80.0}}, impairment=1.0)
    assert all(p["saturation_us"] <= 300.0 for p in station.identified.values())
    above = {**station.identified["deltoid"], "saturation_us": 320.0, "threshold_us": 310.0}
    capped = station._within_limit("deltoid", above)
    assert capped["saturation_us"] == 300.0 and capped["threshold_us"] == 280.0
    events = [e for e in station._events if e.cause == "saturation"]
    assert events and events[-1].detail.startswith("deltoid: identified saturation 320.0")
    result, _ = run_trial(station, 0)
    assert np.isfinite(result.rms_error)
    assert 0.0 <= result.metrics["saturated_share"] <= 1.0


def test_a_weak_patient_saturates_and_says_how_often() -> None:
    # muscles far too weak for the task: the controller asks for everything it may give
    weak = {"deltoid": {"peak_torque_nm": 0.5}, "triceps": {"peak_torque_nm": 0.4}}
    station = _exo(weak, max_pulse_width_us=150.0, support_fraction=0.0)
    result, events = run_trial(station, 0)
    assert result.metrics["saturated_share"] > 0.2
    assert [e.cause for e in events].count("saturation") >= 1
    assert np.isfinite(result.rms_error)


def test_a_population_patients_own_parameters_win_over_the_protocols_in_every_station() -> None:
    from sim.protocol import PlanarFesProtocol, PlanarHybridProtocol
    from sim.stations.planar_fes import PlanarFesStation
    from sim.stations.planar_hybrid import PlanarHybridStation

    patient = draw("chronic_stroke", 2)
    ctx = {"virtual_patient": patient.record()}
    arm = patient.arm()
    short: dict[str, Any] = {"trials": 1, "movement_s": 2.0, "padding_s": 0.5}
    exo = [
        Exo3dFesStation(
            Exo3dFesProtocol(**short, impairment=imp, spasticity=sp, elbow_tone_nm_per_rad=tone),
            arm,
            0,
            context=ctx,
        )
        for imp, sp, tone in ((0.0, 0.0, 0.0), (1.0, 1.0, 20.0))
    ]
    for station in exo:
        assert station.spasticity == patient.spasticity
        assert station.elbow_tone_nm_per_rad == patient.elbow_tone_nm_per_rad
    # nor does the controllers' assumed patient read them
    assert np.array_equal(exo[0].closed_loop_model().drive, exo[1].closed_loop_model().drive)
    for imp in (0.0, 1.0):
        planar = PlanarFesStation(
            PlanarFesProtocol(trials=1, impairment=imp, identification="never"),
            arm,
            0,
            context=ctx,
        )
        assert planar.patient.impairment == patient.impairment
    for sp in (0.0, 1.0):
        hybrid = PlanarHybridStation(
            PlanarHybridProtocol(trials=1, spasticity=sp), arm, 0, context=ctx
        )
        assert hybrid.spasticity == patient.spasticity
    # without a draw (legacy patients, fidelity benches) the protocol's values still hold
    legacy = PlanarHybridStation(PlanarHybridProtocol(trials=1, spasticity=0.7), arm, 0)
    assert legacy.spasticity == 0.7


def test_the_virtual_patients_fields_carry_the_simulation_mark() -> None:
    from sim.protocol import PlanarFesProtocol, PlanarHybridProtocol

    def marked(model: Any) -> set[str]:
        props = model.model_json_schema()["properties"]
        return {k for k, v in props.items() if v.get("group") == "simulation"}

    assert marked(Exo3dFesProtocol) == {"impairment", "spasticity", "elbow_tone_nm_per_rad"}
    # planar_fes: a population patient's participation replaces the protocol's too
    assert marked(PlanarFesProtocol) == {"impairment", "participation"}
    assert marked(PlanarHybridProtocol) == {"spasticity"}
    # still accepted: an old stored protocol loads
    assert Exo3dFesProtocol.model_validate({"impairment": 0.3, "spasticity": 0.1}).impairment == 0.3
