"""planar_hybrid identifies its friction compensation and the held arm from its own test."""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from sim.control.hybrid import HybridGains
from sim.identify_planar import (
    ExcursionRecording,
    arm_truth,
    fit_arm,
    fit_friction,
    relative_error_percent,
)
from sim.patient import ArmAnthropometrics
from sim.population import draw
from sim.protocol import PlanarHybridProtocol
from sim.station import run_trial
from sim.stations.planar_hybrid import PlanarHybridStation

SEED = 4
#: two patients who differ only in hidden plant parameters (robot friction, arm tone)
HIDDEN_A: dict[str, Any] = {"robot": {"friction_scale": 0.8}, "elbow_tone_nm_per_rad": 1.0}
HIDDEN_B: dict[str, Any] = {"robot": {"friction_scale": 1.5}, "elbow_tone_nm_per_rad": 3.0}


def _station(
    overrides: dict[str, Any],
    context: dict[str, Any] | None = None,
    mode: str = "passive",
    **fields: Any,
) -> PlanarHybridStation:
    patient = draw("chronic_stroke", SEED, overrides)
    protocol = PlanarHybridProtocol(trials=2, mode=mode, trajectory="straight", **fields)  # type: ignore[arg-type]
    return PlanarHybridStation(
        protocol,
        patient.arm(),
        seed=1,
        context={"virtual_patient": patient.record(), **(context or {})},
    )


def test_friction_fit_recovers_the_robot_alone_friction_of_each_joint() -> None:
    station = PlanarHybridStation(
        PlanarHybridProtocol(trials=1, mode="robot_alone"), ArmAnthropometrics(), seed=2
    )
    fit = station.friction_fit
    assert fit is not None
    b1, b2, c1, c2 = station._test_friction()
    # the truth drifts joint by joint; the fit sees each joint's own friction
    assert b1 != b2
    assert relative_error_percent(fit.joint_b_f, (b1, b2)) < 5.0
    assert relative_error_percent(fit.joint_tau_c, (c1, c2)) < 2.0
    # and the controller compensates with their mean, not the nominal 0.5 / 0.8
    assert station.controller.gains.friction_b_f == pytest.approx(0.5 * (b1 + b2), rel=0.05)
    assert station.controller.gains.friction_tau_c == pytest.approx(0.5 * (c1 + c2), rel=0.02)
    assert station.controller.gains.friction_tau_c != HybridGains().friction_tau_c


def test_same_recorded_data_gives_identical_controllers_for_different_hidden_plants() -> None:
    a = _station(HIDDEN_A)
    recordings = json.loads(json.dumps(a.identification_data()))
    b_replayed = _station(HIDDEN_B, {"identification_recordings": recordings})
    assert b_replayed.controller.gains == a.controller.gains
    assert b_replayed.identified_models == a.identified_models
    # the same patient B identified from its own data gets a controller that follows it
    b_own = _station(HIDDEN_B)
    assert b_own.controller.gains != a.controller.gains
    ratio = b_own.controller.gains.friction_tau_c / a.controller.gains.friction_tau_c
    assert ratio == pytest.approx(1.5 / 0.8, rel=0.2)
    stiff_a = np.linalg.norm(np.asarray(a.identified_models["arm"]["stiffness"]))
    stiff_b = np.linalg.norm(np.asarray(b_own.identified_models["arm"]["stiffness"]))
    assert stiff_b > 1.5 * stiff_a  # a stiffer arm (tone 3 against 1 Nm/rad)


def test_the_recording_round_trips_and_rejects_bad_shapes() -> None:
    rec = _station(HIDDEN_A).identification_recording
    again = ExcursionRecording.from_dict(json.loads(json.dumps(rec.as_dict())))
    assert fit_friction(again) == fit_friction(rec)
    assert fit_arm(again) == fit_arm(rec)
    bad = rec.as_dict()
    bad["tau"] = bad["tau"][:-1]
    with pytest.raises(ValueError, match="tau"):
        ExcursionRecording.from_dict(bad)
    with pytest.raises(ValueError, match="lacks"):
        ExcursionRecording.from_dict({"dt": 0.02})


def test_identification_error_is_a_trial_metric_and_the_arm_is_not_the_fits_form() -> None:
    station = _station(HIDDEN_A)
    result, events = run_trial(station, 0)
    assert [e.cause for e in events if e.cause == "identification_failure"] == []
    m = result.metrics
    for name in (
        "id_vaf_friction_percent",
        "id_friction_viscous_error_percent",
        "id_friction_coulomb_error_percent",
        "id_vaf_arm_percent",
        "id_arm_stiffness_error_percent",
        "id_arm_damping_error_percent",
        "id_failed",
    ):
        assert name in m and np.isfinite(m[name])
        assert name in {q.name for q in _kind_metrics()}
    assert m["id_failed"] == 0.0
    assert m["id_friction_coulomb_error_percent"] < 10.0
    # joint springs seen through the arm's Jacobian, a delayed reflex: no linear model fits
    arm = station.arm_fit
    assert arm is not None and arm.vaf_percent < 99.0
    k_true, _ = arm_truth(
        arm.center,
        station.shoulder,
        station.arm.upper_arm_length_m,
        station.arm.forearm_length_m,
        station._subject.stiffness,
        station._subject.damping,
        station._subject.rest_angles,
    )
    assert m["id_arm_stiffness_error_percent"] == pytest.approx(
        relative_error_percent(arm.stiffness, k_true)
    )
    assert m["id_arm_stiffness_error_percent"] > 1.0


def _kind_metrics() -> list[Any]:
    from sim.stations.planar_hybrid import KIND

    return list(KIND.metrics)


def test_a_recording_without_motion_is_an_identification_failure_not_an_exception() -> None:
    rec = _station(HIDDEN_A).identification_recording
    still = replace(
        rec,
        theta=np.repeat(rec.theta[:1], rec.n, axis=0),
        dtheta=np.zeros_like(rec.dtheta),
        end_point=np.repeat(rec.end_point[:1], rec.n, axis=0),
    )
    station = _station(HIDDEN_A, {"identification_recordings": {"excursion": still.as_dict()}})
    assert station.friction_fit is None and station.arm_fit is None
    assert station.controller.gains.friction_tau_c == HybridGains().friction_tau_c
    result, events = run_trial(station, 0)
    assert [e.cause for e in events].count("identification_failure") == 2
    assert result.metrics["id_failed"] == 1.0
    # reported once, with the session's first tick
    assert "identification_failure" not in [e.cause for e in run_trial(station, 1)[1]]


def test_a_torque_held_at_the_limit_is_a_named_event() -> None:
    """The event's bookkeeping: the fuzzy law asks at most 8 Nm, so the controller is
    replaced by one that asks more than the limit (alternating, so the robot stays put)
    and the motion limits are opened; the supervisor still clips at 96 Nm."""
    from sim.control.hybrid import HybridOutput
    from sim.safety import SafetyLimits, SafetySupervisor
    from sim.stations.planar_hybrid import MAX_JOINT_TORQUE_NM

    def station(ask_nm: float) -> PlanarHybridStation:
        protocol = PlanarHybridProtocol(trials=1, mode="robot_alone", trajectory="straight")
        st = PlanarHybridStation(protocol, ArmAnthropometrics(), seed=1)
        st.limits = replace(
            st.limits,
            workspace_min_m=(-9.0, -9.0),
            workspace_max_m=(9.0, 9.0),
            max_path_deviation_m=9.0,
            max_speed_m_s=1e3,
        )
        st.supervisor = SafetySupervisor(
            SafetyLimits(max_joint_torque_nm=MAX_JOINT_TORQUE_NM, max_joint_speed_rad_s=1e3)
        )
        real = st.controller.step
        flip = [1.0]

        def step(*args: Any, **kwargs: Any) -> HybridOutput:
            out = real(*args, **kwargs)
            flip[0] = -flip[0]
            out.tau = np.array([flip[0] * ask_nm, -flip[0] * ask_nm])
            return out

        st.controller.step = step  # type: ignore[method-assign]
        return st

    result, events = run_trial(station(150.0), 0)
    assert [e.cause for e in events].count("torque_saturated") == 1  # once per episode
    assert result.metrics["torque_saturated_s"] == pytest.approx(result.duration_s, abs=0.03)
    result, events = run_trial(station(50.0), 0)
    assert "torque_saturated" not in [e.cause for e in events]
    assert result.metrics["torque_saturated_s"] == 0.0


def test_the_subject_finds_its_own_nearest_point_unless_switched() -> None:
    def trial(reads_controller: bool) -> dict[str, np.ndarray]:
        protocol = PlanarHybridProtocol(trials=1, mode="active", trajectory="figure_eight")
        station = PlanarHybridStation(protocol, ArmAnthropometrics(), seed=1)
        assert station.subject_reads_controller_index is False
        station.subject_reads_controller_index = reads_controller
        return run_trial(station, 0)[0].samples

    own, own_again, controllers = trial(False), trial(False), trial(True)
    assert np.array_equal(own["x"], own_again["x"])
    n = min(own["x"].shape[0], controllers["x"].shape[0])
    assert not np.allclose(own["x"][:n], controllers["x"][:n], rtol=0.0, atol=1e-9)
