"""Phase-lead ILC (paper 003 eq. 9): convergence on a delay plant, guards, masking."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sim.ilc import PhaseLead


def _delay_plant(u: np.ndarray, delay: int, gain: float) -> np.ndarray:
    y = np.zeros_like(u)
    y[delay:] = gain * u[:-delay]
    return y


def test_phase_lead_converges_on_a_pure_delay_plant() -> None:
    n, delay = 200, 5
    t = np.arange(n) / 40.0
    r = np.sin(2 * np.pi * 0.2 * t)[:, None] * np.minimum(1.0, t[:, None])
    ilc = PhaseLead(gain=0.5, lead=delay, pad="zero")
    u = np.zeros((n, 1))
    norms = []
    for _ in range(15):
        e = r - _delay_plant(u, delay, gain=1.2)
        norms.append(float(np.sqrt(np.mean(e[delay:-delay] ** 2))))
        u = ilc.update(u, e)
    assert norms[-1] < 1e-3 * norms[0]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(norms))


@pytest.mark.parametrize("gain", [-0.1, float("nan")])
def test_refuses_negative_or_nan_gain(gain: float) -> None:
    with pytest.raises(ValueError):
        PhaseLead(gain=gain, lead=3)


def test_refuses_negative_lead_and_mismatched_lengths() -> None:
    with pytest.raises(ValueError):
        PhaseLead(gain=0.2, lead=-1)
    with pytest.raises(ValueError):
        PhaseLead(0.2, 1).update(np.zeros((10, 1)), np.zeros((9, 1)))


def test_mask_learns_only_on_the_stimulated_joints() -> None:
    ilc = PhaseLead(gain=0.2, lead=2, mask=[0, 1, 0, 0, 1])
    e = np.ones((20, 5))
    u_next = ilc.update(np.zeros((20, 5)), e)
    assert np.all(u_next[:, [0, 2, 3]] == 0.0)
    assert np.all(u_next[:, [1, 4]] == pytest.approx(0.2))


def test_update_uses_the_error_lambda_samples_ahead_padded_at_the_end() -> None:
    ilc = PhaseLead(gain=1.0, lead=3)
    e = np.arange(10.0)
    np.testing.assert_array_equal(ilc.update(np.zeros(10), e), [3, 4, 5, 6, 7, 8, 9, 9, 9, 9])


def test_zero_phase_filter_removes_high_frequency_but_keeps_the_trend() -> None:
    n = 400
    slow = np.linspace(0.0, 1.0, n)
    fast = 0.2 * np.sin(2 * np.pi * 10.0 * np.arange(n) / 40.0)
    ilc = PhaseLead(gain=1.0, lead=0, cutoff_hz=1.0)
    out = ilc.update(np.zeros(n), slow + fast)
    assert np.max(np.abs(out[20:-20] - slow[20:-20])) < 0.02
