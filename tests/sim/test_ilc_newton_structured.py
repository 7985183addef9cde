"""Newton ILC's structured inner solve (issue 20) equals the sample-by-sample algorithm.

The reference is :class:`sim.ilc.NormOptimal` without its lifted operator: the Riccati
recursion (S10) with one ``np.linalg.inv`` per sample and the recursions (S8)-(S9)
sample by sample, the algorithm the Newton update ran before it was restructured.
Everything is compared within :data:`sim.ilc_newton.EQUALITY_RTOL` of the largest entry
of the reference, and the inner iterations must be the same in number.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.fidelity.exo3d_fes import participant
from sim.ilc import NormOptimal
from sim.ilc_newton import EQUALITY_RTOL, NewtonILC, _lower_band, _RecursiveNormOptimal
from sim.protocol import Exo3dFesProtocol
from sim.runner import BatchSink, run_session
from sim.stations.exo3d_fes import _BE, Exo3dFesStation

_GAINS = ("fb", "ff", "fs", "phi", "psi", "acl", "bcl")


class _SampleBySample(NormOptimal):
    """The recursions of :class:`sim.ilc.NormOptimal` on every update (no operator)."""

    MAX_OPERATOR_ENTRIES = 0


def _close(new: np.ndarray, ref: np.ndarray, what: str) -> None:
    scale = float(np.max(np.abs(ref)))
    gap = float(np.max(np.abs(new - ref)))
    assert gap <= EQUALITY_RTOL * max(scale, 1e-300), (what, gap, scale)


def _reference_solve(
    newton: NewtonILC, lin: tuple[np.ndarray, ...], e: np.ndarray
) -> tuple[np.ndarray, int]:
    """:meth:`NewtonILC.solve`'s loop on the sample-by-sample norm-optimal ILC."""
    a, b, c, d = lin
    inner = _SampleBySample(a, b, c, d, newton.Q, newton.R, n_samples=e.shape[0])
    norm0 = float(np.linalg.norm(e))
    dv = np.zeros((e.shape[0], inner.model.n_inputs))
    residual, iterations, last = e, 0, norm0
    for _ in range(newton.max_inner_iterations):
        if newton._converged(residual, norm0):
            break
        dv = inner.update(dv, residual)
        residual = e - inner.model.simulate(dv)
        iterations += 1
        now = float(np.linalg.norm(residual))
        if last - now < newton.stall_tolerance * norm0:
            break
        last = now
    return dv, iterations


def _random_ltv(
    rng: np.random.Generator, n: int, ns: int, m: int, p: int, ltv_out: bool, feedthrough: bool
) -> tuple[np.ndarray, ...]:
    a = 0.9 * np.eye(ns) + 0.05 * rng.standard_normal((n, ns, ns))
    b = rng.standard_normal((n, ns, m))
    c = rng.standard_normal((n, p, ns) if ltv_out else (p, ns))
    if feedthrough:
        d = 0.1 * rng.standard_normal((n, p, m) if ltv_out else (p, m))
    else:
        d = np.zeros((p, m))
    return a, b, c, d


@pytest.mark.parametrize(
    ("m", "ltv_out", "feedthrough"),
    [(2, False, False), (2, True, True), (1, False, True), (3, True, False)],
)
def test_riccati_gains_equal_the_per_sample_inverse_recursion(
    m: int, ltv_out: bool, feedthrough: bool
) -> None:
    rng = np.random.default_rng(20 + m)
    n, ns, p = 120, 6, m
    a, b, c, d = _random_ltv(rng, n, ns, m, p, ltv_out, feedthrough)
    q, r = np.diag(rng.uniform(5.0, 40.0, p)), np.eye(m) + 0.1 * np.ones((m, m))
    new = _RecursiveNormOptimal(a, b, c, d, q, r, n_samples=n)._riccati(n)
    ref = _SampleBySample(a, b, c, d, q, r, n_samples=n)._riccati(n)
    for name, x, y in zip(_GAINS, new, ref, strict=True):
        assert x.shape == y.shape, name
        _close(x, y, name)
    assert float(np.max(np.abs(ref[0]))) > 0.1  # the feedback gains are not trivial


@pytest.mark.parametrize(("m", "ltv_out", "feedthrough"), [(1, True, True), (3, False, True)])
def test_newton_step_equals_the_sample_by_sample_solve_for_other_input_counts(
    m: int, ltv_out: bool, feedthrough: bool
) -> None:
    rng = np.random.default_rng(7 + m)
    n, ns, p = 150, 5, m
    lin = _random_ltv(rng, n, ns, m, p, ltv_out, feedthrough)
    e = np.cumsum(rng.standard_normal((n, p)), axis=0) * 0.01
    newton = NewtonILC(Q=30.0, R=1.0, tolerance=1e-6, absolute_tolerance=0.0)
    step = newton.solve(lin, e)
    dv, iterations = _reference_solve(newton, lin, e)
    assert step.inner_iterations == iterations >= 2
    _close(step.dv, dv, "dv")


def test_lower_band_is_the_block_bidiagonal_matrix() -> None:
    rng = np.random.default_rng(5)
    steps, n = 4, 3
    m = rng.standard_normal((steps, n, n))
    ab = _lower_band(m)
    size, kd = (steps + 1) * n, 2 * n - 1
    dense = np.eye(size)
    for t in range(steps):
        dense[(t + 1) * n : (t + 2) * n, t * n : (t + 1) * n] = -m[t]
    from_band = np.zeros((size, size))
    for j in range(size):
        for i in range(j, min(size, j + kd + 1)):
            from_band[i, j] = ab[i - j, j]
    np.testing.assert_array_equal(from_band, dense)
    assert ab.flags.f_contiguous  # LAPACK's order: no copy per solve


@pytest.fixture(scope="module")
def issue_sized_linearization() -> tuple[NewtonILC, tuple[np.ndarray, ...], np.ndarray]:
    """The first Newton update of the fidelity bench's participant 0: 20 s at 40 Hz."""
    protocol = Exo3dFesProtocol(
        trials=1,
        task="front",
        reach_fraction=0.8,
        movement_s=10.0,
        padding_s=5.0,
        algorithm="newton",
        impairment=1.0,
        spasticity=0.0,
        elbow_tone_nm_per_rad=1.0,
        support_fraction=0.8,
        seed=0,
    )
    station = Exo3dFesStation(protocol, participant(0), seed=0)
    captured: list[tuple[tuple[np.ndarray, ...], np.ndarray]] = []
    real = station.newton.solve

    def solve(lin: tuple[np.ndarray, ...], e: np.ndarray) -> object:
        captured.append((tuple(np.asarray(x) for x in lin), np.asarray(e)))
        return real(lin, e)

    station.newton.solve = solve  # type: ignore[method-assign,assignment]
    run_session(station, BatchSink())
    assert len(captured) == 1
    lin, e = captured[0]
    return station.newton, lin, e


def test_newton_step_equals_the_sample_by_sample_solve_at_the_issue_size(
    issue_sized_linearization: tuple[NewtonILC, tuple[np.ndarray, ...], np.ndarray],
) -> None:
    newton, lin, e = issue_sized_linearization
    a, b, _, _ = lin
    assert e.shape == (801, len(_BE)) and a.shape == (801, 16, 16) and b.shape == (801, 16, 2)
    step = newton.solve(lin, e)
    dv, iterations = _reference_solve(newton, lin, e)
    assert step.inner_iterations == iterations >= 1
    _close(step.dv, dv, "dv")
    # and at a tighter threshold, where the inner solve runs several iterations
    strict = NewtonILC(newton.Q, newton.R, tolerance=1e-6, absolute_tolerance=0.0)
    step = strict.solve(lin, e)
    dv, iterations = _reference_solve(strict, lin, e)
    assert step.inner_iterations == iterations >= 3
    _close(step.dv, dv, "dv (strict)")


def test_gains_equal_the_reference_on_the_issue_sized_linearization(
    issue_sized_linearization: tuple[NewtonILC, tuple[np.ndarray, ...], np.ndarray],
) -> None:
    newton, (a, b, c, d), e = issue_sized_linearization
    n = e.shape[0]
    new = _RecursiveNormOptimal(a, b, c, d, newton.Q, newton.R, n_samples=n)._riccati(n)
    ref = _SampleBySample(a, b, c, d, newton.Q, newton.R, n_samples=n)._riccati(n)
    for name, x, y in zip(_GAINS, new, ref, strict=True):
        _close(x, y, name)
