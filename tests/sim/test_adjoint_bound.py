"""The adjoint ILC's gain bound against ``2 / ||G||^2`` of the lifted operator built with numpy.

The lifted matrix is built here from the state-space matrices alone (Markov
parameters by matrix powers, a lower-triangular Toeplitz matrix) and its
largest singular value taken with ``numpy.linalg.svd``; ``Adjoint.gain_bound``
must be at most ``2 / ||G||^2`` (it may be conservative: it uses the
frequency-response peak for LTI plants) and within a few percent of it for
trials as long as the station's.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.ilc import Adjoint, StateSpace
from sim.ilc_extra import LiftedAdjoint
from sim.patient import ArmAnthropometrics
from sim.protocol import PlanarFesProtocol
from sim.stations.planar_fes import PlanarFesStation


def lifted_numpy(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, n: int) -> np.ndarray:
    """SISO lifted matrix: ``G[i, j] = D`` on the diagonal, ``C A^(i-j-1) B`` below."""
    h = np.zeros(n)
    h[0] = float(d[0, 0])
    x = b.copy()
    for k in range(1, n):
        h[k] = float((c @ x)[0, 0])
        x = a @ x
    g = np.zeros((n, n))
    for i in range(n):
        g[i, : i + 1] = h[i::-1]
    return g


def _bound_numpy(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, n: int) -> float:
    sigma = float(np.linalg.svd(lifted_numpy(a, b, c, d, n), compute_uv=False)[0])
    return 2.0 / sigma**2


def _second_order(wn: float, zeta: float, dt: float) -> tuple[np.ndarray, ...]:
    from scipy.signal import cont2discrete

    a = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    b = np.array([[0.0], [wn * wn]])
    c = np.array([[1.0, 0.0]])
    d = np.zeros((1, 1))
    ad, bd, cd, dd, _ = cont2discrete((a, b, c, d), dt, method="zoh")
    return ad, bd, cd, dd


@pytest.mark.parametrize(
    ("wn", "zeta", "n", "within"),
    [
        (6.0, 0.7, 240, 0.05),  # 6 s at 40 Hz, a paper-003 trial
        (12.0, 0.3, 240, 0.05),
        # an overdamped low-pass plant's lifted norm approaches its DC gain slowly:
        # the frequency-response bound is 9 % low at 6 s and within 5 % only at 30 s
        (3.0, 1.2, 240, 0.10),
        (3.0, 1.2, 1200, 0.05),
    ],
)
def test_gain_bound_is_at_most_and_near_two_over_lifted_norm_squared(
    wn: float, zeta: float, n: int, within: float
) -> None:
    a, b, c, d = _second_order(wn, zeta, 0.025)
    law = Adjoint(StateSpace(a, b, c, d), 0.01)
    exact = _bound_numpy(a, b, c, d, n)
    bound = law.gain_bound(n)
    assert bound <= exact * (1.0 + 1e-9)
    assert bound >= (1.0 - within) * exact
    # the lifted-norm variant is 2 / ||G||^2 itself
    assert LiftedAdjoint(StateSpace(a, b, c, d), 0.01).gain_bound(n) == pytest.approx(
        exact, rel=1e-6
    )


def test_the_stations_nominal_plant() -> None:
    """planar_fes's own nominal closed-loop model (PD + muscle + arm) at its trial length."""
    station = PlanarFesStation(PlanarFesProtocol(ilc_law="adjoint"), ArmAnthropometrics(), seed=0)
    plant = station.nominal_plant
    a, b, c, d = plant.at(0)
    n = station._ref.n  # the station's trial length (500 samples)
    exact = _bound_numpy(a, b, c, d, n)
    bound = Adjoint(plant, 1e-6).gain_bound(n)
    assert bound <= exact * (1.0 + 1e-9)
    # the frequency-response bound is 7 % below 2/||G||^2 at this length (conservative)
    assert bound >= 0.90 * exact
    assert LiftedAdjoint(plant, 1e-6).gain_bound(n) == pytest.approx(exact, rel=1e-6)
    # numpy's lifted matrix is the model's own (the adjoint is its transpose)
    g = lifted_numpy(a, b, c, d, 40)
    np.testing.assert_allclose(plant.lifted(40), g, atol=1e-12)
    e = np.random.default_rng(0).standard_normal(40)
    np.testing.assert_allclose(plant.adjoint(e)[:, 0], g.T @ e, atol=1e-10)


def test_a_gain_above_the_numpy_bound_is_refused() -> None:
    a, b, c, d = _second_order(6.0, 0.7, 0.025)
    exact = _bound_numpy(a, b, c, d, 240)
    with pytest.raises(ValueError, match="cannot converge"):
        Adjoint(StateSpace(a, b, c, d), 1.01 * exact, n_samples=240)
    # and on the nominal plant the numpy bound really is where monotone convergence ends
    g = lifted_numpy(a, b, c, d, 240)
    for k, monotone in ((0.98 * exact, True), (1.05 * exact, False)):
        m = np.eye(240) - k * g @ g.T
        assert (np.linalg.norm(m, 2) <= 1.0 + 1e-9) == monotone
