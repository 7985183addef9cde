"""Hammerstein muscle: IRC inverse round trip, threshold, saturation, delay."""

from __future__ import annotations

import numpy as np
import pytest

from sim.muscle import HammersteinMuscle


def test_inverse_recruitment_round_trips() -> None:
    muscle = HammersteinMuscle(5.0)
    a = np.linspace(0.001, 1.0, 50)
    np.testing.assert_allclose(muscle.recruitment(muscle.inverse_recruitment(a)), a, atol=1e-12)
    pw = np.linspace(41.0, 249.0, 50)
    np.testing.assert_allclose(muscle.inverse_recruitment(muscle.recruitment(pw)), pw, atol=1e-6)


def test_recruitment_threshold_and_saturation() -> None:
    muscle = HammersteinMuscle(5.0, threshold_us=40.0, saturation_us=250.0)
    assert muscle.recruitment([0.0, 40.0, 250.0, 300.0]) == pytest.approx([0, 0, 1, 1])
    assert muscle.inverse_recruitment(0.0) == 0.0


def test_step_response_is_delayed_and_settles_at_peak_torque() -> None:
    muscle = HammersteinMuscle(8.0, delay_s=0.02)
    first = muscle.step(300.0, 0.02)
    assert first == pytest.approx(0.0, abs=1e-12)  # the transport delay
    torques = [muscle.step(300.0, 0.025) for _ in range(200)]
    assert torques[-1] == pytest.approx(8.0, rel=1e-3)
    assert np.all(np.diff(torques) >= -1e-12)  # critically damped: no overshoot
    muscle.reset()
    assert muscle.activation == 0.0
