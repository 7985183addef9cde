"""Station planar_fes: plan and labels, identification fits the true muscle, ILC lowers
the error, an e-stopped trial does not learn, state round trip, and no input, disturbance
or model error ever makes the applied pulse width exceed the patient's maximum.

The e-stop, pulse-width, state round-trip and declaration checks every kind shares
are in ``test_station_conformance.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.control.linearizing import LinearizingController
from sim.kinds import get_kind, make_station
from sim.muscle import HammersteinMuscle
from sim.patient import ArmAnthropometrics, RecoveryState
from sim.plants.planar_arm import PlanarArmKinematics
from sim.protocol import PlanarFesProtocol
from sim.safety import SafetyLimits, SafetySupervisor
from sim.station import run_trial
from sim.stations.planar_fes import PlanarFesStation, planar_reference

ARM = ArmAnthropometrics()
MODEL = {
    "params": {
        "peak_torque_nm": 6.0,
        "threshold_us": 45.0,
        "saturation_us": 240.0,
        "natural_frequency_rad_s": 2.8,
        "delay_s": 0.02,
    },
    "age_days": 1.0,
}


def test_reference_runs_from_55_to_95_percent_of_the_arm_after_a_5_s_wait() -> None:
    kin = PlanarArmKinematics(ARM)
    ref = planar_reference(kin, 20, 7.5)
    r = np.linalg.norm(ref.hand, axis=1)
    assert ref.t[-1] == pytest.approx(12.475)
    assert r[0] == pytest.approx(0.55 * kin.length_m) and r[-1] == pytest.approx(
        0.95 * kin.length_m
    )
    assert np.all(r[ref.t < 5.0] == r[0])
    np.testing.assert_allclose(kin.hand(ref.shoulder, ref.elbow), ref.hand, atol=1e-9)
    angle = np.degrees(np.arctan2(-ref.hand[-1, 0], ref.hand[-1, 1]))
    assert angle == pytest.approx(20.0)


@pytest.mark.parametrize("angle_deg", [20, 40])
def test_shoulder_on_line_puts_the_hand_on_the_task_line_at_any_elbow(angle_deg: int) -> None:
    kin = PlanarArmKinematics(ARM)
    line = np.radians(90 + angle_deg)
    for elbow in np.linspace(0.3, 2.2, 12):
        shoulder, rate = kin.shoulder_on_line(float(elbow), 0.7, line)
        x, y = kin.hand_xy(shoulder, float(elbow))
        assert np.arctan2(y, x) == pytest.approx(line, abs=1e-12)
        ahead, _ = kin.shoulder_on_line(float(elbow) + 1e-6, 0.0, line)
        assert rate == pytest.approx(0.7 * (ahead - shoulder) / 1e-6, rel=1e-4)


def test_robot_keeps_the_hand_on_the_line_while_fes_lags_along_it() -> None:
    """Eq. (6): the shoulder reference is the point where the forearm line meets the path."""
    protocol = PlanarFesProtocol(
        trials=1, unassisted_tracking=False, identification="never", impairment=0.0
    )
    station = PlanarFesStation(protocol, ARM, seed=0, context={"muscle_model": MODEL})
    result, _ = run_trial(station, 0)
    s = result.samples
    a = np.radians(20)
    along = np.array([-np.sin(a), np.cos(a)])
    offset = np.column_stack([s["hand_x"] - s["ref_x"], s["hand_y"] - s["ref_y"]])
    along_mm = 1000 * np.sqrt(np.mean((offset @ along) ** 2))
    across_mm = 1000 * np.sqrt(np.mean((offset @ np.array([along[1], -along[0]])) ** 2))
    assert along_mm > 15.0  # the first trial (feedback only) lags along the line
    assert across_mm < 0.2 * along_mm


def test_plan_identifies_only_without_a_recent_model_and_counts_trials() -> None:
    protocol = PlanarFesProtocol(
        trials=4, tasks=[{"angle_deg": 20}, {"angle_deg": 40, "speed": "fast"}]
    )
    kind = get_kind("planar_fes")
    fresh = make_station("planar_fes", protocol, ARM, 0)
    labels = [p.label for p in fresh.plan]
    assert labels == ["identification"] + ["unassisted"] * 4 + ["assisted"] * 4 + ["unassisted"] * 4
    blocks = [p.block for p in fresh.plan]
    assert blocks == ["identification"] + ["start"] * 4 + ["assisted"] * 4 + ["end"] * 4
    assert fresh.planned_trials == 13 == len(kind.planned(protocol))
    assert fresh.plan == kind.planned(protocol)  # the API sizes a session with the kind's plan
    context = {"muscle_model": MODEL}
    known = make_station("planar_fes", protocol, ARM, 0, context=context)
    assert known.planned_trials == 12
    assert known.plan == kind.planned(protocol, context)
    old = make_station(
        "planar_fes", protocol, ARM, 0, context={"muscle_model": {**MODEL, "age_days": 30.0}}
    )
    assert old.planned_trials == 13
    assisted = [p for p in known.plan if p.label == "assisted"]
    tasks = [(p.params["angle_deg"], p.params["speed"]) for p in assisted]
    assert tasks == [(20, "slow"), (20, "slow"), (40, "fast"), (40, "fast")]
    assert [p.task for p in assisted] == ["a20_slow", "a20_slow", "a40_fast", "a40_fast"]
    unassisted = [p.task for p in known.plan if p.label == "unassisted"]
    assert unassisted == list(kind.unassisted_tasks) * 2


def test_identification_trial_fits_the_true_muscle_and_is_exposed() -> None:
    protocol = PlanarFesProtocol(trials=1, unassisted_tracking=False, identification="always")
    station = PlanarFesStation(protocol, ARM, seed=3)
    result, _ = run_trial(station, 0)
    assert result.label == "identification"
    model = station.identified_model
    assert model is not None and model["muscle"] == "triceps" and model["vaf_percent"] > 90.0
    true = station.patient.true_params
    assert model["params"]["threshold_us"] == pytest.approx(true["threshold_us"], abs=15.0)
    assert station.muscle_params == model["params"]  # the controller now uses the fit


def test_assisted_ilc_lowers_the_error_and_unassisted_trials_have_no_fes() -> None:
    protocol = PlanarFesProtocol(
        trials=5,
        ilc_law="adjoint",
        assist_as_needed=False,
        identification="never",
        impairment=0.0,
        participation=0.2,
        unassisted_tracking=True,
    )
    station = PlanarFesStation(protocol, ARM, seed=1, context={"muscle_model": MODEL})
    results = [run_trial(station, k)[0] for k in range(station.planned_trials)]
    assisted = [r for r in results if r.label == "assisted"]
    unassisted = [r for r in results if r.label == "unassisted"]
    assert len(assisted) == 5 and len(unassisted) == 8
    assert assisted[-1].rms_error < 0.6 * assisted[0].rms_error
    assert all(r.metrics["peak_pulse_width_us"] == 0.0 for r in unassisted)
    assert all(r.samples["pw_triceps_us"].max() > 0 for r in assisted)
    assert {r.metrics["unassisted_block"] for r in unassisted} == {0.0, 1.0}
    assert 0.0 <= assisted[-1].metrics["voluntary_share"] <= 1.0
    assert station.recovery_state["trials"] == 13


def test_an_estopped_trial_does_not_learn() -> None:
    # that the e-stop zeroes stimulation at once and holds: test_station_conformance.py
    protocol = PlanarFesProtocol(trials=2, unassisted_tracking=False, identification="never")
    station = PlanarFesStation(protocol, ARM, seed=0, context={"muscle_model": MODEL})
    station.begin_trial(0)
    for _ in range(300):
        station.tick()
    before = station.get_state()
    station.estop()
    while not station.trial_finished:
        station.tick()
    result = station.end_trial()
    assert result.metrics["ilc_updated"] == 0.0
    after = station.get_state()
    np.testing.assert_array_equal(after["ilc_v_a20_slow"], before["ilc_v_a20_slow"])
    np.testing.assert_array_equal(after["trials_learned"], before["trials_learned"])
    np.testing.assert_array_equal(after["recovery"], before["recovery"])  # no practice credited


def test_state_round_trip_keeps_plan_model_and_ilc_memory() -> None:
    protocol = PlanarFesProtocol(trials=2, unassisted_tracking=False, identification="always")
    first = PlanarFesStation(protocol, ARM, seed=2)
    run_trial(first, 0)
    run_trial(first, 1)
    state = first.get_state()
    # resumed with the model stored meanwhile: the plan must not shift
    second = PlanarFesStation(protocol, ARM, seed=2, context={"muscle_model": MODEL})
    second.set_state(state)
    assert [p.label for p in second.plan] == [p.label for p in first.plan]
    assert second.muscle_params == pytest.approx(first.muscle_params)
    np.testing.assert_array_equal(second.get_state()["ilc_v_a20_slow"], state["ilc_v_a20_slow"])


def test_recovery_rises_with_voluntary_practice_and_slackens_under_assistance() -> None:
    state = RecoveryState()
    engaged = state
    slack = state
    for _ in range(50):
        engaged = engaged.after_trial(0.8)
        slack = slack.after_trial(0.0)
    assert engaged.capacity(0.6) > state.capacity(0.6) > slack.capacity(0.6)
    carried = RecoveryState.from_dict(engaged.as_dict()).next_session()
    assert carried.fast == 0.0 and carried.slow == engaged.slow and carried.sessions == 1
    assert RecoveryState().capacity(0.0) == 1.0


def test_protocol_refuses_more_tasks_than_trials_naming_the_field() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError) as info:
        PlanarFesProtocol(trials=1, tasks=[{"angle_deg": 20}, {"angle_deg": 40}])
    assert info.value.errors()[0]["loc"] == ("tasks",)
    with pytest.raises(ValidationError):
        PlanarFesProtocol(tasks=[{"angle_deg": 30}])


muscle_params = st.fixed_dictionaries(
    {
        "peak_torque_nm": st.floats(0.2, 40.0),
        "threshold_us": st.floats(0.0, 150.0),
        "saturation_us": st.floats(160.0, 300.0),
        "natural_frequency_rad_s": st.floats(0.6, 30.0),
        "delay_s": st.floats(0.0, 0.08),
    }
)


@settings(max_examples=300, deadline=None)
@given(
    params=muscle_params,
    limit=st.floats(1.0, 300.0),
    demand=st.one_of(st.floats(-1e6, 1e6), st.sampled_from([np.nan, np.inf, -np.inf])),
    elbow=st.floats(-10.0, 10.0),
    rate=st.floats(-100.0, 100.0),
)
def test_linearizer_and_supervisor_never_exceed_the_maximum(
    params: dict[str, float], limit: float, demand: float, elbow: float, rate: float
) -> None:
    lin = LinearizingController(HammersteinMuscle.from_params(params))
    supervisor = SafetySupervisor(SafetyLimits(max_pulse_width_us=limit))
    wanted = lin.pulse_width(demand, elbow, rate)
    out, _ = supervisor.filter({"pw_triceps_us": wanted})
    assert 0.0 <= out["pw_triceps_us"] <= limit


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    params=muscle_params,
    limit=st.floats(5.0, 300.0),
    shift=st.floats(-50.0, 50.0),
    impairment=st.floats(0.0, 1.0),
    participation=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**16),
    kick=st.floats(-20.0, 20.0),
)
def test_no_input_disturbance_or_model_error_exceeds_the_patient_maximum(
    params: dict[str, float],
    limit: float,
    shift: float,
    impairment: float,
    participation: float,
    seed: int,
    kick: float,
) -> None:
    protocol = PlanarFesProtocol(
        trials=1,
        unassisted_tracking=False,
        identification="never",
        max_pulse_width_us=limit,
        impairment=impairment,
        participation=participation,
        seed=seed,
    )
    station = PlanarFesStation(
        protocol, ARM, seed=1, context={"muscle_model": {"params": params, "age_days": 0.0}}
    )
    station.begin_trial(0)
    # an arbitrary learned input (even a wild one) and a disturbance kick on the elbow
    station._v["a20_slow"] = station._v["a20_slow"] + shift * np.sin(np.arange(station._n))
    station.data.qvel[1] = kick
    for _ in range(60):
        tick = station.tick()
        assert 0.0 <= tick.commands["pw_triceps_us"] <= limit
    assert station._cols["pw_triceps_us"].max() <= limit


def test_replay_poses_follow_the_stored_angles() -> None:
    protocol = PlanarFesProtocol(trials=1, unassisted_tracking=False, identification="never")
    station = PlanarFesStation(protocol, ARM, seed=0, context={"muscle_model": MODEL})
    result, _ = run_trial(station, 0)
    s = result.samples
    for i in (0, 250, len(s["t"]) - 1):
        hand = next(p for p in station.pose_from_samples(s, i) if p.name == "hand")
        # stored angles are the measured (noisy) ones: within encoder noise of the hand
        assert np.hypot(hand.position[0] - s["hand_x"][i], hand.position[1] - s["hand_y"][i]) < 3e-3
        assert hand.position[2] == pytest.approx(s["ref_z"][i])
