"""The planar_hybrid station: trials, metrics, the hybrid controller, safety trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.control.hybrid import HybridController
from sim.paths import planar_path
from sim.patient import ArmAnthropometrics
from sim.plants.five_bar import FiveBarParams, inverse_kinematics, jacobian
from sim.protocol import PlanarHybridProtocol
from sim.safety import MotionLimits, SafetySupervisor, check_motion
from sim.stations import make_station
from sim.stations.planar_hybrid import PlanarHybridStation, run_trial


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


def test_tick_carries_torques_forces_and_speed(arm: ArmAnthropometrics) -> None:
    station = PlanarHybridStation(PlanarHybridProtocol(mode="robot_alone"), arm, 0)
    station.begin_trial(0)
    tick = station.tick()
    for key in ("tau1_nm", "tau2_nm", "force_t_n", "force_n_n", "speed_cm_s", "x_cm", "y_cm"):
        assert key in tick.commands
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
    trip = check_motion(MotionLimits(), **base)  # type: ignore[arg-type]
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


def test_estop_zeroes_the_motors_at_once_and_holds(arm: ArmAnthropometrics) -> None:
    station = PlanarHybridStation(PlanarHybridProtocol(mode="active"), arm, 0)
    station.begin_trial(0)
    for _ in range(10):
        station.tick()
    station.estop()
    assert station.commands_zeroed() and station.estopped
    tick = station.tick()
    assert tick.commands["tau1_nm"] == 0.0 and tick.commands["tau2_nm"] == 0.0
    assert [e.cause for e in tick.events] == ["estop"]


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
