"""Station exo3d_fes: learning over trials, resume, samples, protocol.

The e-stop, pulse-width, state round-trip and declaration checks every kind shares
are in ``test_station_conformance.py``.
"""

from __future__ import annotations

import time

import numpy as np
import pydantic
import pytest

from sim.kinds import get_kind, make_station
from sim.patient import ArmAnthropometrics
from sim.protocol import Exo3dFesProtocol
from sim.samples import decode, encode
from sim.station import run_trial
from sim.stations.exo3d_fes import Exo3dFesStation, run_batch


def test_phase_lead_ilc_reduces_the_error_over_five_trials(
    short_protocol: Exo3dFesProtocol, arm: ArmAnthropometrics
) -> None:
    results = run_batch(short_protocol, arm, seed=0)
    errors = [r.rms_error for r in results]
    assert len(results) == 5
    assert errors[0] > 0.05  # PD alone leaves a large error on the weak joints
    assert errors[-1] < 0.5 * errors[0]
    assert set(results[0].joint_rms_error) == set("abcde")
    assert results[-1].rms_error == pytest.approx(
        0.5 * (results[-1].joint_rms_error["b"] + results[-1].joint_rms_error["e"])
    )
    assert results[-1].metrics["peak_pulse_width_us"] <= 300.0


def test_results_are_reproducible_for_a_seed(
    short_protocol: Exo3dFesProtocol, arm: ArmAnthropometrics
) -> None:
    p = short_protocol.model_copy(update={"trials": 2})
    a = [r.rms_error for r in run_batch(p, arm, seed=4)]
    b = [r.rms_error for r in run_batch(p, arm, seed=4)]
    assert a == b


def test_samples_follow_the_schema_and_survive_encoding(
    short_protocol: Exo3dFesProtocol, arm: ArmAnthropometrics
) -> None:
    station = Exo3dFesStation(short_protocol, arm, 0)
    result, _ = run_trial(station, 0)
    assert set(result.samples) == set(station.sample_schema)
    n = len(result.samples["t"])
    assert n == round(station.trial_duration_s / station.control_period_s) + 1
    decoded = decode(encode(result.samples))
    np.testing.assert_array_equal(decoded["q_e"], result.samples["q_e"])
    for key in ("mean_pulse_width_deltoid_us", "mean_pulse_width_triceps_us", "hand_rms_error_m"):
        assert np.isfinite(result.metrics[key])


def test_pulse_width_respects_the_patient_maximum(arm: ArmAnthropometrics) -> None:
    p = Exo3dFesProtocol(movement_s=4.0, padding_s=1.0, trials=2, max_pulse_width_us=90.0)
    results = run_batch(p, arm, seed=0)
    assert max(r.metrics["peak_pulse_width_us"] for r in results) <= 90.0


def test_state_resumes_learning_in_a_fresh_station(
    short_protocol: Exo3dFesProtocol, arm: ArmAnthropometrics
) -> None:
    original = Exo3dFesStation(short_protocol, arm, 0)
    for k in range(2):
        run_trial(original, k)
    resumed = Exo3dFesStation(short_protocol, arm, 0)
    resumed.set_state({k: v.copy() for k, v in original.get_state().items()})
    third_original = run_trial(original, 2)[0].rms_error
    third_resumed = run_trial(resumed, 2)[0].rms_error
    fresh_first = run_trial(Exo3dFesStation(short_protocol, arm, 0), 0)[0].rms_error
    assert third_resumed == pytest.approx(third_original, rel=1e-6)
    assert third_resumed < 0.7 * fresh_first
    with pytest.raises(ValueError):
        resumed.set_state({"ilc_v": np.zeros((3, 5))})


def test_body_poses_and_reference_are_world_frame(
    short_protocol: Exo3dFesProtocol, arm: ArmAnthropometrics
) -> None:
    station = Exo3dFesStation(short_protocol, arm, 0)
    station.begin_trial(0)
    station.tick()
    poses = {p.name: p for p in station.body_poses()}
    assert {"upper_arm", "forearm", "hand"} <= set(poses)
    for pose in poses.values():
        assert pose.position.shape == (3,)
        assert np.linalg.norm(pose.wxyz) == pytest.approx(1.0)
    assert np.linalg.norm(poses["hand"].position - station.reference_position()) < 0.05


def test_make_station_and_protocol_validation(arm: ArmAnthropometrics) -> None:
    assert get_kind("exo3d_fes").protocol is Exo3dFesProtocol
    station = make_station("exo3d_fes", Exo3dFesProtocol(), arm, 1)
    assert station.kind == "exo3d_fes" and station.error_unit == "rad"
    # the kind registry (sim.kinds.get_kind) refuses an unknown kind with a KeyError
    # naming the known ones (before the registry: a ValueError from make_station)
    with pytest.raises(KeyError, match=r"unknown station kind 'nope'.*exo3d_fes"):
        make_station("nope", Exo3dFesProtocol(), arm, 1)
    for bad in (
        {"reach_fraction": float("nan")},
        {"max_pulse_width_us": 301},
        {"extra": 1},
        {"movement_s": float("inf")},
        {"trials": 0},
    ):
        with pytest.raises(pydantic.ValidationError):
            Exo3dFesProtocol(**bad)
    for name, field in Exo3dFesProtocol.model_fields.items():
        assert field.description, name


def test_batch_speed_is_reported(arm: ArmAnthropometrics) -> None:
    p = Exo3dFesProtocol(trials=3)
    start = time.perf_counter()
    results = run_batch(p, arm, seed=0)
    wall = time.perf_counter() - start
    simulated = sum(r.duration_s for r in results)
    print(
        f"exo3d_fes batch: {simulated:.1f} s simulated in {wall:.2f} s, "
        f"realtime factor {simulated / wall:.0f}"
    )


def test_unassisted_tracking_runs_four_tasks_before_and_after_without_stimulation(
    arm: ArmAnthropometrics,
) -> None:
    p = Exo3dFesProtocol(trials=1, movement_s=2.0, padding_s=0.5, unassisted_tracking=True)
    station = Exo3dFesStation(p, arm, 0)
    assert station.planned_trials == len(get_kind("exo3d_fes").planned(p)) == 9
    v_before = station.get_state()["ilc_v"]
    labels, blocks, tasks = [], [], []
    for k in range(9):
        result, _ = run_trial(station, k)
        labels.append(result.label)
        blocks.append(result.block)
        tasks.append(result.task)
        if result.label == "unassisted":
            assert result.metrics["peak_pulse_width_us"] == 0.0
            assert result.metrics["ilc_updated"] == 0.0
    assert labels == ["unassisted"] * 4 + ["assisted"] + ["unassisted"] * 4
    assert blocks == ["start"] * 4 + ["assisted"] + ["end"] * 4
    standard = ["front_0.8", "side_0.8", "between_0.8", "front_1"]
    assert tasks == [*standard, "front_0.8", *standard]
    assert not np.array_equal(station.get_state()["ilc_v"], v_before)  # only the assisted learned


def test_run_batch_runs_the_whole_plan_unassisted_tests_included(arm: ArmAnthropometrics) -> None:
    # a deliberate change with the session plan: run_batch runs every planned trial, as a
    # session does; before, it ran only the first protocol.trials of them (here: one
    # unassisted test and no assisted trial)
    p = Exo3dFesProtocol(trials=1, movement_s=2.0, padding_s=0.5, unassisted_tracking=True)
    results = run_batch(p, arm, seed=0)
    assert [r.index for r in results] == list(range(9))
    assert [r.label for r in results] == ["unassisted"] * 4 + ["assisted"] + ["unassisted"] * 4
    station = Exo3dFesStation(p, arm, 0)
    one_by_one = [run_trial(station, k)[0].rms_error for k in range(9)]
    assert [r.rms_error for r in results] == one_by_one


def test_newton_algorithm_runs_and_reports_its_update_time(arm: ArmAnthropometrics) -> None:
    p = Exo3dFesProtocol(trials=2, movement_s=2.0, padding_s=0.5, algorithm="newton")
    results = run_batch(p, arm, seed=0)
    assert results[1].rms_error < results[0].rms_error
    assert all(r.metrics["ilc_update_s"] > 0 for r in results)


def test_ticks_carry_each_stimulated_joints_error(
    short_protocol: Exo3dFesProtocol, arm: ArmAnthropometrics
) -> None:
    station = Exo3dFesStation(short_protocol, arm, 0)
    station.begin_trial(0)
    ticks = [station.tick() for _ in range(80)]
    for tick in ticks:
        # the joint errors are live-panel telemetry; commands are what reaches the plant
        b, e = tick.telemetry["error_b_rad"], tick.telemetry["error_e_rad"]
        assert tick.error == pytest.approx(float(np.hypot(b, e)))
        assert set(tick.commands) == {"pw_deltoid_us", "pw_triceps_us"}
    assert max(abs(t.telemetry["error_b_rad"]) for t in ticks) > 0.0
