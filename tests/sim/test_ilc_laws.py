"""ILC laws of paper 003: norm-optimal equals its lifted closed form, adjoint converges
monotonically inside its gain bound and refuses gains outside it, phase-lead converges
on a delay plant, and the LTV path is real."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sim.control.linearizing import closed_loop_model
from sim.control.pd import PDController
from sim.ilc import Adjoint, NormOptimal, PhaseLead, StateSpace


def random_stable(rng: np.random.Generator, n: int, m: int, p: int) -> tuple[np.ndarray, ...]:
    a = rng.standard_normal((n, n))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))
    return (
        a,
        rng.standard_normal((n, m)),
        rng.standard_normal((p, n)),
        0.3 * rng.standard_normal((p, m)),
    )


@pytest.mark.parametrize("seed", range(5))
def test_norm_optimal_equals_lifted_closed_form_on_random_stable_lti(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m, p, horizon = 3, 2, 2, 25
    a, b, c, d = random_stable(rng, n, m, p)
    q = np.diag(rng.uniform(0.5, 3.0, p))
    r = np.diag(rng.uniform(0.2, 2.0, m))
    u = rng.standard_normal((horizon, m))
    e = rng.standard_normal((horizon, p))
    g = StateSpace(a, b, c, d).lifted(horizon)
    qb, rb = np.kron(np.eye(horizon), q), np.kron(np.eye(horizon), r)
    expected = u.ravel() + np.linalg.solve(g.T @ qb @ g + rb, g.T @ qb @ e.ravel())
    got = NormOptimal(a, b, c, d, q, r).update(u, e)
    np.testing.assert_allclose(got.ravel(), expected, atol=1e-9)


def test_norm_optimal_ltv_equals_lifted_closed_form() -> None:
    rng = np.random.default_rng(42)
    horizon, n = 20, 2
    a = np.stack([0.5 * np.eye(n) + 0.3 * rng.standard_normal((n, n)) for _ in range(horizon)])
    b = rng.standard_normal((horizon, n, 1))
    c = rng.standard_normal((1, n))
    d = np.zeros((1, 1))
    model = StateSpace(a, b, c, d)
    g = model.lifted(horizon)
    e = rng.standard_normal((horizon, 1))
    expected = np.linalg.solve(30.0 * g.T @ g + np.eye(horizon), 30.0 * g.T @ e.ravel())
    got = NormOptimal(a, b, c, d, 30.0, 1.0).update(np.zeros((horizon, 1)), e)
    np.testing.assert_allclose(got.ravel(), expected, atol=1e-9)
    with pytest.raises(ValueError, match="LTV model has 20"):
        NormOptimal(a, b, c, d, 1.0, 1.0).update(np.zeros((5, 1)), np.zeros((5, 1)))


def test_norm_optimal_iterations_drive_the_model_error_down_monotonically() -> None:
    model = closed_loop_model(2.7, 0.37, 5.78, PDController(), 0.025)
    a, b, c, d = model.at(0)
    law = NormOptimal(a, b, c, d, 30.0, 1.0)
    r = np.sin(np.linspace(0, np.pi, 200))[:, None]
    u = np.zeros_like(r)
    norms = []
    for _ in range(6):
        e = r - model.simulate(u)
        norms.append(float(np.linalg.norm(e)))
        u = law.update(u, e)
    assert all(b2 < b1 for b1, b2 in itertools.pairwise(norms)), norms
    assert norms[-1] < 0.2 * norms[0]


def test_adjoint_equals_lifted_transpose() -> None:
    rng = np.random.default_rng(3)
    model = StateSpace(*random_stable(rng, 3, 2, 2))
    e = rng.standard_normal((15, 2))
    np.testing.assert_allclose(model.adjoint(e).ravel(), model.lifted(15).T @ e.ravel(), atol=1e-12)


def test_adjoint_converges_monotonically_for_gains_inside_the_bound() -> None:
    model = closed_loop_model(2.7, 0.37, 5.78, PDController(), 0.025)
    n = 300
    bound = Adjoint(model, 0.01, n_samples=n).gain_bound(n)
    r = (1 - np.cos(np.linspace(0, 2 * np.pi, n)))[:, None]
    for gain in (0.2, 0.5 * bound, 0.95 * bound):
        law = Adjoint(model, gain, n_samples=n)
        u = np.zeros_like(r)
        norms = []
        for _ in range(8):
            e = r - model.simulate(u)
            norms.append(float(np.linalg.norm(e)))
            u = law.update(u, e)
        assert all(b2 < b1 for b1, b2 in itertools.pairwise(norms)), (gain, norms)


def test_adjoint_refuses_gains_outside_the_bound() -> None:
    model = closed_loop_model(2.7, 0.37, 5.78, PDController(), 0.025)
    bound = Adjoint(model, 0.01, n_samples=200).gain_bound(200)
    with pytest.raises(ValueError, match="cannot converge"):
        Adjoint(model, 1.05 * bound, n_samples=200)
    late = Adjoint(model, 1.05 * bound)  # no length yet: checked at the first update
    with pytest.raises(ValueError, match="cannot converge"):
        late.update(np.zeros((200, 1)), np.ones((200, 1)))
    with pytest.raises(ValueError):
        Adjoint(model, 0.0)


def test_phase_lead_converges_on_a_delay_plant() -> None:
    # y(t) = 0.8 u(t - 5) + 0.1 u(t - 6): a pure delay with a little smoothing
    n, delay = 200, 5
    a = np.zeros((6, 6))
    a[1:, :-1] = np.eye(5)
    b = np.zeros((6, 1))
    b[0, 0] = 1.0
    c = np.zeros((1, 6))
    c[0, delay - 1] = 0.8
    c[0, delay] = 0.1
    plant = StateSpace(a, b, c, np.zeros((1, 1)))
    r = np.sin(np.linspace(0, 2 * np.pi, n))[:, None] ** 2
    r[: delay + 1] = 0.0
    law = PhaseLead(0.5, delay)
    u = np.zeros_like(r)
    norms = []
    for _ in range(15):
        e = r - plant.simulate(u)
        norms.append(float(np.linalg.norm(e)))
        u = law.update(u, e)
    assert norms[-1] < 0.05 * norms[0], norms


def test_phase_lead_without_lead_is_slower_on_the_delay_plant() -> None:
    n = 120
    a = np.zeros((4, 4))
    a[1:, :-1] = np.eye(3)
    b = np.zeros((4, 1))
    b[0, 0] = 1.0
    c = np.zeros((1, 4))
    c[0, 3] = 1.0
    plant = StateSpace(a, b, c, np.zeros((1, 1)))
    r = np.sin(np.linspace(0, np.pi, n))[:, None]

    def final(lead: int) -> float:
        law = PhaseLead(0.5, lead)
        u = np.zeros_like(r)
        for _ in range(10):
            u = law.update(u, r - plant.simulate(u))
        return float(np.linalg.norm(r - plant.simulate(u)))

    assert final(4) < 0.5 * final(0)


def test_norm_optimal_imports_standalone() -> None:
    import importlib

    mod = importlib.import_module("sim.ilc")
    assert mod.NormOptimal.__doc__ and "S10" in mod.NormOptimal.__doc__


def test_norm_optimal_refuses_bad_weights_and_shapes() -> None:
    a, b, c, d = np.eye(2) * 0.5, np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1))
    with pytest.raises(ValueError, match="R must be positive definite"):
        NormOptimal(a, b, c, d, 1.0, 0.0)
    with pytest.raises(ValueError, match="symmetric"):
        NormOptimal(a, b, np.eye(2), np.zeros((2, 1)), np.array([[1.0, 2.0], [0.0, 1.0]]), 1.0)
    law = NormOptimal(a, b, c, d, 1.0, 1.0)
    with pytest.raises(ValueError):
        law.update(np.zeros((10, 2)), np.zeros((10, 1)))
    with pytest.raises(ValueError):
        law.update(np.zeros((10, 1)), np.full((10, 1), np.nan))


def test_norm_optimal_recursion_path_equals_precomputed_operator() -> None:
    rng = np.random.default_rng(9)
    a, b, c, d = random_stable(rng, 3, 1, 1)
    e = rng.standard_normal((40, 1))
    fast = NormOptimal(a, b, c, d, 5.0, 1.0)
    slow = NormOptimal(a, b, c, d, 5.0, 1.0)
    slow.MAX_OPERATOR_ENTRIES = 0  # force the O(N) recursions
    assert slow.operator(40) is None and fast.operator(40) is not None
    np.testing.assert_allclose(slow.update(np.zeros((40, 1)), e), fast.update(np.zeros((40, 1)), e))
