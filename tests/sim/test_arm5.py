"""The 5-DOF arm compiles, steps with random controls without warnings, and unweighs."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.patient import ArmAnthropometrics
from sim.plants.arm5 import HOME_POSE, build_arm5, joint_dof_indices, joint_qpos_indices


@pytest.mark.parametrize("support", [0.0, 0.5, 1.0])
@pytest.mark.parametrize("arm", [ArmAnthropometrics(), ArmAnthropometrics(0.25, 0.22, 0.16, 50.0)])
@pytest.mark.parametrize("timestep", [0.0025, 0.0125])  # the plant and the controller's model
def test_model_steps_with_random_controls_without_warnings(
    arm: ArmAnthropometrics, support: float, timestep: float
) -> None:
    model = build_arm5(arm, support, deltoid_axis_tilt=(0.05, -0.08), timestep=timestep)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    for _ in range(200):
        data.ctrl[:] = rng.uniform(np.maximum(lo, -10.0), np.minimum(hi, 10.0))
        mujoco.mj_step(model, data, nstep=5)
    assert all(w.number == 0 for w in data.warning)
    assert np.all(np.isfinite(data.qpos))


def test_home_keyframe_and_joint_ranges(arm: ArmAnthropometrics) -> None:
    model = build_arm5(arm)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    q = data.qpos[joint_qpos_indices(model)]
    assert q == pytest.approx([HOME_POSE[j] for j in "abcde"])
    assert np.all(model.jnt_limited == 1)
    assert model.jnt_range[model.joint("e").id] == pytest.approx([0.0, 2.27])


def test_segment_masses_follow_the_anthropometric_table(arm: ArmAnthropometrics) -> None:
    model = build_arm5(arm)
    assert model.body("upper_arm").mass[0] == pytest.approx(0.028 * 75)
    assert model.body("forearm").mass[0] == pytest.approx(0.016 * 75)
    assert model.body("hand").mass[0] == pytest.approx(0.006 * 75)
    assert model.body("upper_arm").ipos[2] == pytest.approx(-0.436 * 0.30)


@pytest.mark.parametrize("support", [0.0, 0.3, 1.0])
def test_support_carries_that_fraction_of_the_gravity_torque(
    arm: ArmAnthropometrics, support: float
) -> None:
    model = build_arm5(arm, support)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    dofs = joint_dof_indices(model)
    gravity_load = data.qfrc_bias[dofs]  # zero velocity: pure gravity
    assert abs(gravity_load[1]) > 1.0
    np.testing.assert_allclose(data.qfrc_gravcomp[dofs], support * gravity_load, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"upper_arm_length_m": 0.0},
        {"forearm_length_m": float("nan")},
        {"mass_kg": -3.0},
        {"hand_length_m": 2.0},
    ],
)
def test_anthropometrics_refuse_implausible_values(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        ArmAnthropometrics(**kwargs)


@pytest.mark.parametrize("support", [0.0, 0.4, 0.9])
def test_spring_support_matches_its_formula_at_random_poses(support: float) -> None:
    from sim.plants.arm5 import spring_support_torque

    arm = ArmAnthropometrics()
    model = build_arm5(arm, support)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    dofs = joint_dof_indices(model)
    for _ in range(5):
        data.qpos[:] = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        formula = spring_support_torque(model, data, support)
        np.testing.assert_allclose(data.qfrc_gravcomp[dofs], formula, atol=1e-9)
        # and it is that fraction of the gravity torque (bias at zero velocity)
        np.testing.assert_allclose(formula, support * data.qfrc_bias[dofs], atol=1e-9)


def test_springs_never_carry_more_than_the_armeo_maximum() -> None:
    from sim.plants.arm5 import ARMEO_MAX_SUPPORT_KG, spring_support_fraction

    heavy = ArmAnthropometrics(mass_kg=200.0)  # arm 10 kg
    assert spring_support_fraction(heavy, 1.0) == pytest.approx(ARMEO_MAX_SUPPORT_KG / 10.0)
    assert spring_support_fraction(ArmAnthropometrics(), 0.7) == 0.7
    model = build_arm5(heavy, 1.0)
    assert model.body_gravcomp[model.body("forearm").id] == pytest.approx(0.63)
    with pytest.raises(ValueError):
        spring_support_fraction(heavy, 1.5)


def test_deltoid_axis_tilt_rotates_joint_b() -> None:
    from sim.plants.arm5 import deltoid_axis

    model = build_arm5(ArmAnthropometrics(), deltoid_axis_tilt=(0.1, -0.2))
    axis = model.jnt_axis[model.joint("b").id]
    np.testing.assert_allclose(axis, deltoid_axis((0.1, -0.2)), atol=1e-9)
    assert np.linalg.norm(axis) == pytest.approx(1.0)
    assert axis @ np.array([0.0, -1.0, 0.0]) > 0.97
