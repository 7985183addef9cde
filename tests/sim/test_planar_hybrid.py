"""The planar_hybrid station: trials, metrics, the hybrid controller, safety trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.control.hybrid import HybridController, HybridGains
from sim.kinds import make_station
from sim.paths import planar_path
from sim.patient import ArmAnthropometrics
from sim.plants.five_bar import FiveBarParams, inverse_kinematics, jacobian
from sim.protocol import PlanarHybridProtocol
from sim.safety import MotionLimits, SafetySupervisor, check_motion
from sim.station import run_trial
from sim.stations.planar_hybrid import (
    CONTROL_PERIOD_S,
    SUBJECT_NOISE_TIME_S,
    MovementNoise,
    PlanarHybridStation,
)


def test_active_circle_trial_follows_the_path_and_holds_the_load(
    arm: ArmAnthropometrics,
) -> None:
    station = make_station("planar_hybrid", PlanarHybridProtocol(trajectory="circle"), arm, 0)
    result, events = run_trial(station, 0)
    assert events == []
    assert station.error_unit == "cm"
    m = result.metrics
    assert m["completed"] == 1.0
    assert m["max_path_error_cm"] < 1.25
    assert m["mean_tangential_force_n"] == pytest.approx(-10.0, abs=0.5)
    assert 6.0 < m["mean_speed_cm_s"] < 14.0
    assert set(result.samples) == set(station.sample_schema)
    assert result.rms_error == pytest.approx(
        float(np.sqrt(np.mean(result.samples["path_error_cm"] ** 2)))
    )


def test_fuzzy_beats_pi_on_the_passive_left_oblique_line(arm: ArmAnthropometrics) -> None:
    errors = {}
    for controller in ("fuzzy", "pi"):
        proto = PlanarHybridProtocol(mode="passive", controller=controller)
        result, _ = run_trial(PlanarHybridStation(proto, arm, 0), 0)
        errors[controller] = result.metrics["mean_path_error_cm"]
    assert errors["fuzzy"] < 0.15 < errors["pi"]


def _mean_path_errors(arm: ArmAnthropometrics, trials: int, **fields: object) -> list[float]:
    """Mean path error (cm) of ``trials`` trials on seeds 0.., no protective stop allowed."""
    station = PlanarHybridStation(PlanarHybridProtocol(trials=trials, **fields), arm, 1)
    errors = []
    for k in range(trials):
        result, events = run_trial(station, k)
        assert events == [], f"trial {k} of {fields}: {events}"
        errors.append(result.metrics["mean_path_error_cm"])
    return errors


def test_k_s_changes_the_pi_baseline_and_not_the_fuzzy_controller() -> None:
    robot = FiveBarParams()
    path = planar_path("left_oblique")
    old = HybridGains(k_s=1000.0, position_error_scale=0.6, position_change_scale=0.7)
    rng = np.random.default_rng(3)
    states = []
    for k in range(50):
        p = path.points[40 * k] + 0.004 * rng.standard_normal(2)
        states.append((inverse_kinematics(p, robot), tuple(0.2 * rng.standard_normal(2))))
    for controller, factor in (("fuzzy", 1.0), ("pi", HybridGains().k_s / 1000.0)):
        ctrl_new = HybridController(path, robot, controller)
        ctrl_old = HybridController(path, robot, controller, old)
        for th, dth in states:
            new = ctrl_new.step(th, dth, (0.0, 0.0), 0.0, force_loop=False).tau
            ref = ctrl_old.step(th, dth, (0.0, 0.0), 0.0, force_loop=False).tau
            if controller == "fuzzy":
                np.testing.assert_allclose(new, ref, rtol=1e-9, atol=1e-12)
        # the PI's position torque (without friction compensation) scales with K_s
        ctrl_new.reset(path.points.shape[0] // 2)
        ctrl_old.reset(path.points.shape[0] // 2)
        th = inverse_kinematics(path.points[2000] + np.array([0.003, 0.003]), robot)
        new = ctrl_new.step(th, (0.0, 0.0), (0.0, 0.0), 0.0, force_loop=False).tau
        ref = ctrl_old.step(th, (0.0, 0.0), (0.0, 0.0), 0.0, force_loop=False).tau
        np.testing.assert_allclose(new, factor * ref, rtol=1e-9)


def test_pi_baseline_k_s_reproduces_the_published_passive_error(
    arm: ArmAnthropometrics,
) -> None:
    # K_s is identified from this figure (paper 001, Fig. 10: 1.014 +- 0.298 cm)
    errors = _mean_path_errors(arm, 10, mode="passive", controller="pi")
    assert 1.014 - 0.298 < float(np.mean(errors)) < 1.014 + 0.298


def test_pi_error_is_at_least_five_times_the_fuzzy_one_robot_alone(
    arm: ArmAnthropometrics,
) -> None:
    # not fitted: K_s comes from the passive condition; paper 001: 0.853 / 0.148 = 5.8x
    fuzzy = float(np.mean(_mean_path_errors(arm, 10, mode="robot_alone", controller="fuzzy")))
    pi = float(np.mean(_mean_path_errors(arm, 10, mode="robot_alone", controller="pi")))
    assert fuzzy <= 0.15
    assert pi >= 5.0 * fuzzy


def test_tick_carries_torques_forces_and_speed(arm: ArmAnthropometrics) -> None:
    station = PlanarHybridStation(PlanarHybridProtocol(mode="robot_alone"), arm, 0)
    station.begin_trial(0)
    tick = station.tick()
    # commands are the motor torques applied; forces, speed and position are telemetry
    assert set(tick.commands) == {"tau1_nm", "tau2_nm"}
    for key in ("force_t_n", "force_n_n", "speed_cm_s", "x_cm", "y_cm"):
        assert math.isfinite(tick.telemetry[key])
    assert math.isfinite(tick.error)


def test_controller_pushes_back_towards_the_path_along_the_normal() -> None:
    robot = FiveBarParams()
    path = planar_path("straight")
    ctrl = HybridController(path, robot, "fuzzy")
    ctrl.reset(path.points.shape[0] // 2)
    off = path.points[2000] + np.array([0.003, 0.0])  # 3 mm to the right of the line
    th = inverse_kinematics(off, robot)
    out = ctrl.step(th, (0.0, 0.0), (0.0, 0.0), 0.0, force_loop=False)
    force = np.linalg.solve(jacobian(th[0], th[1], robot).T, out.tau)
    assert force[0] < -1.0  # pushed back to -x
    assert abs(force[1]) < 1e-6 * abs(force[0])  # nothing along the path


@pytest.mark.parametrize(
    ("kwargs", "cause"),
    [
        ({"position": (2.0, -0.5)}, "workspace"),
        ({"path_deviation_m": 0.05}, "path_deviation"),
        ({"speed_m_s": 0.9}, "speed"),
        ({"force_n": 120.0}, "force"),
        ({"force_n": math.nan}, "force"),
    ],
)
def test_each_motion_limit_trips_with_its_cause(kwargs: dict[str, object], cause: str) -> None:
    base: dict[str, object] = {
        "position": (0.0, -0.6),
        "path_deviation_m": 0.0,
        "speed_m_s": 0.1,
        "force_n": 10.0,
    }
    base.update(kwargs)
    trip = check_motion(MotionLimits(), **base)
    assert trip is not None and trip[0] == cause


def test_within_limits_nothing_trips() -> None:
    ok = check_motion(
        MotionLimits(), position=(0.0, -0.6), path_deviation_m=0.001, speed_m_s=0.1, force_n=10.0
    )
    assert ok is None


def test_station_protective_stop_on_a_pushed_off_hand_zeroes_motors(
    arm: ArmAnthropometrics,
) -> None:
    proto = PlanarHybridProtocol(mode="passive", max_path_deviation_cm=0.1)
    station = PlanarHybridStation(proto, arm, 0)
    station.begin_trial(0)
    station.data.qpos[station.model.joint("theta1").qposadr[0]] += 0.01  # 4.5 mm off
    events = []
    for _ in range(5):
        events += station.tick().events
    assert [e.cause for e in events] == ["path_deviation"]
    assert station.estopped and station.commands_zeroed()
    station.reset_estop()
    assert not station.estopped


def test_supervisor_trip_latches_with_its_cause() -> None:
    sup = SafetySupervisor()
    sup.trip("force", "too much", 1.0)
    assert sup.latched and sup.cause == "force"
    out, events = sup.filter({"tau1_nm": 5.0})
    assert out == {"tau1_nm": 0.0} and events[0].cause == "force"


def test_replay_poses_put_the_clamp_on_the_stored_end_point(arm: ArmAnthropometrics) -> None:
    station = PlanarHybridStation(PlanarHybridProtocol(mode="passive"), arm, 0)
    result, _ = run_trial(station, 0)
    i = len(result.samples["t"]) // 2
    poses = {p.name: p for p in station.pose_from_samples(result.samples, i)}
    np.testing.assert_allclose(
        poses["clamp"].position[:2], (result.samples["x"][i], result.samples["y"][i]), atol=1e-9
    )
    np.testing.assert_allclose(poses["hand"].position, poses["clamp"].position, atol=1e-9)


def test_viewer_shows_robot_links_arm_path_and_target(arm: ArmAnthropometrics) -> None:
    import viser

    from sim.viz import SceneStreamer

    station = PlanarHybridStation(PlanarHybridProtocol(mode="active"), arm, 0)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        streamer = SceneStreamer(server, station, station.model)
        assert {"link1", "link2", "link3", "link4", "clamp", "upper_arm", "forearm", "hand"} <= set(
            streamer.frames
        )
        assert len(station.scene_items) == 1  # the planned path polyline
        station.begin_trial(0)
        for _ in range(20):
            station.tick()
        streamer.update()
        clamp = next(p for p in station.body_poses() if p.name == "clamp")
        np.testing.assert_allclose(streamer.frames["clamp"].position, clamp.position)
        np.testing.assert_allclose(streamer.reference.position, station.reference_position())
    finally:
        server.stop()


def test_movement_noise_has_its_sd_and_no_steps() -> None:
    """Drive noise through activation dynamics: the set sd, and far smoother than an OU."""
    sd = (1.5, 0.8)
    noise = MovementNoise(sd)
    rng = np.random.default_rng(3)
    n = 40_000
    white = rng.standard_normal((n, 2))
    out = np.array([noise.step(w) for w in white])[2000:]
    assert np.std(out, axis=0) == pytest.approx(sd, rel=0.1)
    # an Ornstein-Uhlenbeck force of the same sd and correlation time jumps each period
    k = CONTROL_PERIOD_S / SUBJECT_NOISE_TIME_S
    ou = np.zeros(n)
    for i in range(1, n):
        ou[i] = ou[i - 1] * (1.0 - k) + math.sqrt(2.0 * k) * sd[1] * white[i, 1]
    smooth_step = float(np.std(np.diff(out[:, 1])))
    ou_step = float(np.std(np.diff(ou[2000:])))
    assert smooth_step < 0.25 * ou_step
    noise.reset()
    assert noise.step(np.zeros(2)) == [0.0, 0.0]
    with pytest.raises(ValueError, match="sd"):
        MovementNoise((-1.0,))


def test_friction_compensation_does_not_chatter_on_normal_corrections_at_a_reversal() -> None:
    """Near a joint reversal a 5 mm/s correction across the path must not flip the Coulomb term."""
    robot = FiveBarParams()
    path = planar_path("circle", "ccw")
    qd = []
    for i in range(path.points.shape[0]):
        th = inverse_kinematics(path.points[i], robot)
        qd.append(np.linalg.solve(jacobian(th[0], th[1], robot), 0.10 * path.tangents[i]))
    speeds = np.array(qd)
    flips = [i for i in range(50, speeds.shape[0] - 50) if speeds[i, 1] * speeds[i + 1, 1] < 0]
    assert flips
    before = range(flips[0] - 200, flips[0] + 1)
    i = min(before, key=lambda k: abs(abs(speeds[k, 1]) - 0.003))  # joint 2 about to turn over
    th = inverse_kinematics(path.points[i], robot)
    jac = jacobian(th[0], th[1], robot)
    tau_c = HybridGains().friction_tau_c
    for along_path, chatter in ((True, False), (False, True)):
        taus = []
        for sign in (1.0, -1.0):
            v = 0.10 * path.tangents[i] + sign * 0.005 * path.normals[i]
            dth = np.linalg.solve(jac, v)
            ctrl = HybridController(
                path, robot, "fuzzy", HybridGains(friction_along_path=along_path)
            )
            ctrl.reset(i)
            out = ctrl.step(th, (float(dth[0]), float(dth[1])), (0.0, 0.0), 0.0, force_loop=False)
            taus.append(out.tau[1])
        flipped = abs(taus[0] - taus[1]) > tau_c
        assert flipped == chatter, (along_path, taus)
