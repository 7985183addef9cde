"""Newton-method ILC (paper 003 eqs. 12-19): the closed-loop linearization and convergence."""

from __future__ import annotations

import numpy as np
import pytest

from sim.ilc_newton import NewtonILC
from sim.patient import ArmAnthropometrics
from sim.protocol import Exo3dFesProtocol
from sim.station import run_trial
from sim.stations.exo3d_fes import Exo3dFesStation
from sim.stations.exo3d_loop import N_STATES, Exo3dClosedLoop


def _tanh_plant(u: np.ndarray) -> np.ndarray:
    """x(t+1) = 0.7 x + 0.5 tanh(u) + 0.05 x^2, y = x (nonlinear, stable near the task)."""
    x, y = 0.0, np.zeros_like(u)
    for t in range(u.shape[0]):
        y[t] = x
        x = 0.7 * x + 0.5 * np.tanh(u[t]) + 0.05 * x * x
    return y


def _tanh_linearization(u: np.ndarray) -> tuple[np.ndarray, ...]:
    y = _tanh_plant(u)
    n = u.shape[0]
    a = (0.7 + 0.1 * y).reshape(n, 1, 1)
    b = (0.5 * (1.0 - np.tanh(u) ** 2)).reshape(n, 1, 1)
    return a, b, np.ones((1, 1)), np.zeros((1, 1))


def test_newton_ilc_converges_fast_on_a_known_nonlinear_plant_near_its_solution() -> None:
    n = 120
    t = np.arange(n) / 40.0
    u_star = 0.3 * np.sin(2 * np.pi * 0.3 * t) + 0.2
    r = _tanh_plant(u_star)
    u = u_star + 0.05 * np.cos(2 * np.pi * 0.5 * t)  # near the solution
    newton = NewtonILC(Q=30.0, R=1e-4, tolerance=1e-6, absolute_tolerance=0.0)
    norms = []
    for _ in range(3):
        e = r - _tanh_plant(u)
        norms.append(float(np.linalg.norm(e[1:])))
        u = newton.update(u, e, _tanh_linearization(u))
    norms.append(float(np.linalg.norm((r - _tanh_plant(u))[1:])))
    assert norms[1] < 0.05 * norms[0]  # one Newton step removes almost all of it
    assert norms[2] < 0.01 * norms[1]  # and the next converges faster still (quadratic)
    assert newton.last_step is not None and newton.last_step.inner_iterations <= 100


def test_newton_ilc_refuses_bad_settings() -> None:
    with pytest.raises(ValueError):
        NewtonILC(max_inner_iterations=0)
    with pytest.raises(ValueError):
        NewtonILC(tolerance=float("nan"))
    with pytest.raises(ValueError):
        NewtonILC().solve((np.eye(1), np.eye(1), np.eye(1), np.zeros((1, 1))), np.full(5, np.nan))


@pytest.fixture(scope="module")
def loop_and_point() -> tuple[Exo3dClosedLoop, np.ndarray, np.ndarray, int]:
    station = Exo3dFesStation(
        Exo3dFesProtocol(movement_s=4.0, padding_s=1.0, algorithm="newton"),
        ArmAnthropometrics(),
        0,
    )
    loop = station.closed_loop_model()
    rng = np.random.default_rng(0)
    x = loop.initial_state(station.control_model.key("home").qpos)
    x[5:10] = rng.normal(0.0, 0.05, 5)  # moving
    x[10:16] = [0.3, 0.1, 0.2, -0.1, 0.3, 0.25]  # both muscles active
    i = 120
    v = loop.output(x) + np.array([0.15, -0.25])  # flex b, extend e
    return loop, x, v, i


def test_closed_loop_linearization_matches_finite_differences_of_the_full_model(
    loop_and_point: tuple[Exo3dClosedLoop, np.ndarray, np.ndarray, int],
) -> None:
    loop, x, v, i = loop_and_point
    raw = loop._pd(x, v, i)
    assert np.all((raw > 0.05) & (raw < 0.95))  # away from the saturation kinks
    a, b = loop.jacobians(x, v, i)
    h = 1e-5
    a_fd = np.column_stack(
        [
            (
                loop.step(x + h * np.eye(N_STATES)[k], v, i)
                - loop.step(x - h * np.eye(N_STATES)[k], v, i)
            )
            / (2 * h)
            for k in range(N_STATES)
        ]
    )
    b_fd = np.column_stack(
        [
            (loop.step(x, v + h * np.eye(2)[k], i) - loop.step(x, v - h * np.eye(2)[k], i))
            / (2 * h)
            for k in range(2)
        ]
    )
    np.testing.assert_allclose(a, a_fd, atol=1e-4 * np.abs(a_fd).max())
    np.testing.assert_allclose(b, b_fd, atol=1e-4 * np.abs(b_fd).max())
    assert np.abs(b).max() > 0.1  # the input acts


def test_vectorized_linearization_equals_the_per_sample_jacobians(
    loop_and_point: tuple[Exo3dClosedLoop, np.ndarray, np.ndarray, int],
) -> None:
    loop, x, v, i = loop_and_point
    xs = np.repeat(x[None], loop.n_samples, axis=0)
    vs = np.repeat(v[None], loop.n_samples, axis=0)
    a, b = loop.linearize(xs[: i + 1], vs[: i + 1])
    a1, b1 = loop.jacobians(x, v, i)
    np.testing.assert_allclose(a[i], a1, atol=1e-9)
    np.testing.assert_allclose(b[i], b1, atol=1e-12)


def test_newton_station_brings_both_joints_below_0_05_rad_within_three_trials(
    arm: ArmAnthropometrics,
) -> None:
    p = Exo3dFesProtocol(
        movement_s=4.0,
        padding_s=1.0,
        algorithm="newton",
        impairment=1.0,
        elbow_tone_nm_per_rad=1.0,
        spasticity=0.0,
        support_fraction=0.8,
    )
    station = Exo3dFesStation(p, arm, 0)
    results = [run_trial(station, k)[0] for k in range(3)]
    first, last = results[0].joint_rms_error, results[-1].joint_rms_error
    assert first["b"] > 0.05 or first["e"] > 0.05
    assert last["b"] < 0.05 and last["e"] < 0.05, [r.joint_rms_error for r in results]
    assert all(r.metrics["ilc_update_s"] > 0 for r in results)
