"""Five-bar robot of paper 001: kinematics vs the analytic solution, eq. (1), friction eq. (4)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sim.patient import ArmAnthropometrics
from sim.plants.five_bar import (
    GEAR_RATIO,
    MAX_JOINT_TORQUE_NM,
    FiveBarParams,
    build_five_bar,
    forward_kinematics,
    friction_torque,
    inverse_kinematics,
    jacobian,
    joint_inertia,
    set_pose,
)


@pytest.mark.parametrize("point", [(0.0, -0.7), (-0.15, -0.55), (0.14, -0.42), (0.1, -0.6)])
def test_mujoco_end_point_matches_the_analytic_forward_kinematics(
    point: tuple[float, float],
) -> None:
    p = FiveBarParams()
    model = build_five_bar(p)
    data = mujoco.MjData(model)
    set_pose(model, data, point, p)
    th1, th2 = inverse_kinematics(point, p)
    analytic = np.array([p.l1 * math.cos(th1) - p.l4 * math.cos(th2),
                         p.l1 * math.sin(th1) - p.l4 * math.sin(th2)])  # fmt: skip
    np.testing.assert_allclose(analytic, point, atol=1e-12)
    np.testing.assert_allclose(data.site("ft_site").xpos[:2], point, atol=1e-9)
    # the closure holds: both closing sites coincide
    np.testing.assert_allclose(data.site("close3").xpos, data.site("close4").xpos, atol=1e-9)


def test_jacobian_of_eq6_matches_finite_differences() -> None:
    p = FiveBarParams()
    th = np.array(inverse_kinematics((0.05, -0.6), p))
    jac = jacobian(th[0], th[1], p)
    h = 1e-7
    for k in range(2):
        dth = np.zeros(2)
        dth[k] = h
        num = (forward_kinematics(*(th + dth), p) - forward_kinematics(*(th - dth), p)) / (2 * h)
        np.testing.assert_allclose(jac[:, k], num, atol=1e-6)


def test_masses_satisfying_eq1_decouple_the_joints() -> None:
    p = FiveBarParams()
    assert abs(p.decoupling_residual()) < 1e-12
    for th1, th2 in ((-1.2, 1.0), (-0.4, 2.3), (-2.0, 0.5)):
        h = joint_inertia(th1, th2, p)
        assert abs(h[0, 1]) < 1e-9 * h[0, 0]
    # and they stay constant (h11, h22 of eq. 2)
    np.testing.assert_allclose(joint_inertia(-1.2, 1.0, p), joint_inertia(-0.4, 2.3, p), atol=1e-12)


def test_masses_violating_eq1_are_refused() -> None:
    with pytest.raises(ValueError, match=r"eq\. \(1\)"):
        build_five_bar(FiveBarParams(lg4=0.2))


def test_friction_is_viscous_plus_coulomb_eq4() -> None:
    tau = friction_torque([0.5, -0.5, 0.0], b_f=0.4, tau_c=0.8)
    np.testing.assert_allclose(tau, [0.4 * 0.5 + 0.8, -0.4 * 0.5 - 0.8, 0.0])


def test_motors_saturate_at_96_nm_after_the_50_to_1_gear() -> None:
    model = build_five_bar()
    act = model.actuator("motor1")
    assert act.gear[0] == GEAR_RATIO == 50.0
    assert act.ctrlrange[1] * act.gear[0] == pytest.approx(MAX_JOINT_TORQUE_NM)


def test_joint_friction_in_the_plant_is_eq4() -> None:
    p = FiveBarParams()
    model = build_five_bar(p)
    j = model.joint("theta1")
    assert model.dof_damping[j.dofadr[0]] == p.b_f
    assert model.dof_frictionloss[j.dofadr[0]] == p.tau_c


def test_sensor_reads_the_force_the_robot_applies_to_a_held_arm() -> None:
    p = FiveBarParams()
    arm = ArmAnthropometrics()
    model = build_five_bar(p, arm)
    data = mujoco.MjData(model)
    set_pose(model, data, (0.0, -0.6), p, arm=arm)
    # hold the arm still with a stiff elbow and shoulder, push +x with the robot
    model.jnt_stiffness[model.joint("shoulder").id] = 500.0
    model.jnt_stiffness[model.joint("elbow").id] = 500.0
    model.qpos_spring[model.joint("shoulder").qposadr[0]] = data.qpos[
        model.joint("shoulder").qposadr[0]
    ]
    model.qpos_spring[model.joint("elbow").qposadr[0]] = data.qpos[model.joint("elbow").qposadr[0]]
    th = (data.qpos[model.joint("theta1").qposadr[0]], data.qpos[model.joint("theta2").qposadr[0]])
    tau = jacobian(th[0], th[1], p).T @ np.array([8.0, 0.0])
    data.ctrl[:2] = tau / GEAR_RATIO
    mujoco.mj_step(model, data, nstep=500)
    rot = data.site("ft_site").xmat.reshape(3, 3)
    force = rot @ data.sensor("ft_force").data
    np.testing.assert_allclose(force[:2], [8.0, 0.0], atol=0.6)


def test_every_model_compiles_and_steps_with_random_controls() -> None:
    rng = np.random.default_rng(0)
    for arm in (None, ArmAnthropometrics()):
        p = FiveBarParams()
        model = build_five_bar(p, arm)
        data = mujoco.MjData(model)
        set_pose(model, data, (0.0, -0.6), p, arm=arm)
        for _ in range(100):
            data.ctrl[:] = 0.2 * rng.uniform(-1, 1, model.nu) * model.actuator_ctrlrange[:, 1]
            mujoco.mj_step(model, data, nstep=5)
        assert np.all(np.isfinite(data.qpos))
        assert not any(data.warning[i].number for i in range(len(data.warning)))
