"""3-D reach references: IK reaches the end point, ramps are smooth and padded."""

from __future__ import annotations

import numpy as np
import pytest

from sim.patient import ArmAnthropometrics
from sim.plants.arm5 import build_arm5
from sim.trajectories import hand_position, reach_reference


@pytest.mark.parametrize("task", ["front", "side"])
@pytest.mark.parametrize("fraction", [0.6, 0.8, 1.0])
def test_reference_ends_at_the_requested_fraction_of_the_reach(task: str, fraction: float) -> None:
    model = build_arm5(ArmAnthropometrics())
    ref = reach_reference(model, task=task, reach_fraction=fraction, movement_s=4.0, padding_s=1.0)
    assert ref.t.shape[0] == 241
    assert np.linalg.norm(ref.hand[-1] - ref.end_point) < 2e-3
    assert np.linalg.norm(hand_position(model, ref.end_q) - ref.end_point) < 2e-3
    before = ref.t < 1.0
    assert np.all(ref.q[before] == ref.start_q)
    assert np.all(ref.qd[ref.t > 5.0] == 0.0)
    assert np.max(np.abs(np.diff(ref.q, axis=0))) < 0.02  # smooth at 40 Hz


def test_side_task_moves_the_hand_to_the_affected_side() -> None:
    model = build_arm5(ArmAnthropometrics())
    front = reach_reference(model, task="front")
    side = reach_reference(model, task="side")
    assert side.end_point[1] < front.end_point[1] - 0.2
