"""The J^T feedforward of the desired force (a departure from paper 001 eq. (8)) as a switch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.control.hybrid import HybridController, HybridGains
from sim.paths import planar_path
from sim.plants.five_bar import FiveBarParams, inverse_kinematics


def _step(
    feedforward: bool, *, force_loop: bool, measured_t: float
) -> tuple[np.ndarray, float, float]:
    robot = FiveBarParams()
    path = planar_path("left_oblique", "cw")
    ctl = HybridController(path, robot, "fuzzy", HybridGains(force_feedforward=feedforward))
    point = path.points[400] + 0.001 * path.normals[400]  # 1 mm off the path
    th = inverse_kinematics(point, robot)
    t = path.tangents[400]
    force = (float(measured_t * t[0]), float(measured_t * t[1]))
    out = ctl.step(th, (0.0, 0.0), force, -3.0, force_loop=force_loop)
    return out.tau, float(th[0]), float(th[1])


def test_feedforward_is_on_by_default_and_adds_exactly_j_transpose_of_the_desired_force() -> None:
    assert HybridGains().force_feedforward is True
    robot = FiveBarParams()
    tau_on, th1, th2 = _step(True, force_loop=False, measured_t=0.0)
    tau_off, _, _ = _step(False, force_loop=False, measured_t=0.0)
    path = planar_path("left_oblique", "cw")
    ctl = HybridController(path, robot)
    near = ctl.path.nearest(
        (
            robot.l1 * math.cos(th1) - robot.l4 * math.cos(th2),
            robot.l1 * math.sin(th1) - robot.l4 * math.sin(th2),
        ),
        0,
    )
    fx, fy = -3.0 * near.tangent[0], -3.0 * near.tangent[1]
    j11, j12 = -robot.l1 * math.sin(th1), robot.l4 * math.sin(th2)
    j21, j22 = robot.l1 * math.cos(th1), -robot.l4 * math.cos(th2)
    expected = np.array([j11 * fx + j21 * fy, j12 * fx + j22 * fy])
    assert np.abs(expected).max() > 0.05  # a torque the test can see
    assert tau_on - tau_off == pytest.approx(expected, abs=1e-9)


def test_without_feedforward_the_tangent_is_driven_by_the_force_error_alone() -> None:
    # the measured force equals the desired one: eq. (8)'s PI sees no error, so with the
    # feedforward off the torques are those of the loop off with no feedforward
    loop, _, _ = _step(False, force_loop=True, measured_t=-3.0)
    none, _, _ = _step(False, force_loop=False, measured_t=-3.0)
    assert loop == pytest.approx(none, abs=1e-12)
    # with a force error the PI acts, feedforward or not
    err_on, _, _ = _step(True, force_loop=True, measured_t=0.0)
    ff_only, _, _ = _step(True, force_loop=False, measured_t=0.0)
    err_off, _, _ = _step(False, force_loop=True, measured_t=0.0)
    assert err_on - ff_only == pytest.approx(err_off - none, abs=1e-9)
