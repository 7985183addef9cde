"""Workspace identification, the nine references, inverse kinematics, deltoid axis fit."""

from __future__ import annotations

import numpy as np
import pytest

from sim.patient import ArmAnthropometrics
from sim.plants.arm5 import build_arm5, deltoid_axis
from sim.trajectories import REACH_FRACTIONS, hand_position, inverse_kinematics, reach_reference
from sim.workspace import (
    TARGETS,
    ReachCapacity,
    fit_deltoid_axis,
    identify_workspace,
    tilt_from_axis,
)


def test_inverse_kinematics_round_trip_at_random_poses() -> None:
    model = build_arm5(ArmAnthropometrics())
    cap = ReachCapacity()
    rng = np.random.default_rng(3)
    for _ in range(6):
        q = np.array([rng.uniform(*cap.ranges[j]) for j in "abcde"])
        point = hand_position(model, q)
        solved = inverse_kinematics(model, point, q + rng.normal(0.0, 0.2, 5))
        assert np.linalg.norm(hand_position(model, solved) - point) < 1e-3


def test_workspace_points_lie_ahead_to_the_side_and_between() -> None:
    model = build_arm5(ArmAnthropometrics())
    ws = identify_workspace(model)
    shoulder = model.body("upper_arm").pos
    front, side, between = (ws.points[t] for t in TARGETS)
    assert front[0] - shoulder[0] > 0.55  # near full reach straight ahead
    assert abs(front[1] - shoulder[1]) < 0.02
    assert side[1] < shoulder[1] - 0.4  # out to the affected (right, -y) side
    np.testing.assert_allclose(between, 0.5 * (front + side))
    weak = identify_workspace(model, ReachCapacity.for_impairment(1.0))
    assert weak.points["front"][0] < front[0] - 0.03  # less reach when impaired


@pytest.mark.parametrize("task", TARGETS)
def test_nine_references_reach_their_fraction_of_the_distance(task: str) -> None:
    model = build_arm5(ArmAnthropometrics())
    ws = identify_workspace(model)
    ends = []
    for fraction in REACH_FRACTIONS:
        ref = reach_reference(
            model, task=task, reach_fraction=fraction, movement_s=10.0, padding_s=5.0, workspace=ws
        )  # type: ignore[arg-type]
        assert ref.t.shape[0] == 801  # 20 s at 40 Hz
        expected = ws.start_point + fraction * (ws.points[task] - ws.start_point)
        assert np.linalg.norm(ref.hand[-1] - expected) < 2e-3
        ends.append(ref.end_point)
    assert np.linalg.norm(ends[2] - ends[0]) > 0.1


def test_deltoid_axis_is_recovered_from_noisy_elbow_positions() -> None:
    rng = np.random.default_rng(0)
    true_axis = deltoid_axis((0.07, -0.05))
    # elbow on a circle about the axis through the shoulder
    u = np.cross(true_axis, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    w = np.cross(true_axis, u)
    angles = np.linspace(0.3, 1.2, 40)
    pts = 0.3 * (np.outer(np.cos(angles), w) + np.outer(np.sin(angles), u))
    pts += 0.002 * rng.standard_normal(pts.shape)
    fit = fit_deltoid_axis(pts)
    assert np.degrees(np.arccos(min(1.0, fit.axis @ true_axis))) < 1.5
    assert fit.rms_residual_m < 0.004
    yaw, pitch = tilt_from_axis(true_axis)
    assert (yaw, pitch) == pytest.approx((0.07, -0.05))
    with pytest.raises(ValueError):
        fit_deltoid_axis(np.outer(np.linspace(0, 1, 5), [1.0, 0.0, 0.0]))
