"""Newton-method ILC with norm-optimal ILC inside (paper 003, eqs. (15)-(19)).

The Newton-method update for a nonlinear plant :math:`q_u = g(v)` is

.. math::

    v_{k+1} = v_k + g'(v_k)^{-1} e_k                                       \\quad (15)

with :math:`g'(v_k)` the plant's linearization around trial k, the linear
time-varying (LTV) system

.. math::

    \\tilde x(t+1) = A(t) \\tilde x(t) + B(t) \\tilde v(t), \\quad
    \\tilde q_u(t) = C(t) \\tilde x(t) + D(t) \\tilde v(t)                 \\quad (16)

whose matrices are the Jacobians of the closed loop (12) along trial k
(eq. 17). The inverse is never formed: the update :math:`\\Delta v_{k+1}` solves

.. math::

    e_k = g'(v_k)\\, \\Delta v_{k+1}                                          \\quad (18)

which is itself an ILC problem on the LTV model, solved between trials by
norm-optimal ILC: on inner iteration j the cost

.. math::

    J_{j+1} = \\sum_t (e_k - e_{k,j})^T Q (e_k - e_{k,j})
            + (\\Delta v_{j+1} - \\Delta v_j)^T R (\\Delta v_{j+1} - \\Delta v_j)  \\quad (19)

is minimized, where :math:`e_{k,j} = g'(v_k) \\Delta v_j` is the model's
output. Paper 003 uses :math:`Q = 30 I`, :math:`R = I` and stops after 100
inner iterations or when the error reaches a threshold.

The norm-optimal step on the LTV model is :class:`sim.ilc.NormOptimal`
(Riccati solution (S10) once per Newton update, O(N) recursions (S8)-(S9) per
inner iteration).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim.ilc import NormOptimal, StateSpace

__all__ = ["NewtonILC", "NewtonStep"]

FloatArray = npt.NDArray[np.float64]


class _RecursiveNormOptimal(NormOptimal):
    """:class:`sim.ilc.NormOptimal` without the precomputed lifted operator.

    The LTV model changes every trial, so building the ``(N m, N p)`` operator
    (worth it for an LTI model used over many trials) would cost more than the
    few inner iterations it speeds up; every update runs the O(N) recursions.
    """

    MAX_OPERATOR_ENTRIES = 0


@dataclass(frozen=True)
class NewtonStep:
    """What one Newton update did.

    Attributes
    ----------
    dv : (N, m) the update :math:`\\Delta v_{k+1}` of eq. (18).
    inner_iterations : norm-optimal iterations run on the LTV model.
    residual_ratio : :math:`\\|e_k - g'(v_k) \\Delta v\\| / \\|e_k\\|` at the end.
    seconds : wall time of the inner solve (the linearization is not included).
    """

    dv: FloatArray
    inner_iterations: int
    residual_ratio: float
    seconds: float


class NewtonILC:
    """Newton-method ILC (paper 003 eqs. 15, 18, 19) on a given LTV linearization.

    Parameters
    ----------
    Q, R : float or array_like
        Norm-optimal weights on the inner tracking error and input change
        (paper 003: ``Q = 30 I``, ``R = I``).
    max_inner_iterations : int
        Upper bound on the inner norm-optimal iterations (paper 003: 100).
    tolerance : float
        Stop the inner iterations when the model error is this fraction of
        :math:`\\|e_k\\|` or less (the "preset threshold").
    absolute_tolerance : float
        ... or when its RMS per output channel is below this (error units).
    stall_tolerance : float
        ... or when an inner iteration lowers :math:`\\|e_k - e_{k,j}\\|` by less
        than this fraction of :math:`\\|e_k\\|` (the rest of the error is out of
        the model's reach, e.g. where a muscle is saturated or silent).

    Examples
    --------
    >>> newton = NewtonILC(Q=30.0, R=1.0)
    >>> step = newton.solve((A, B, C, D), e)                  # doctest: +SKIP
    >>> v_next = v + step.dv                                  # doctest: +SKIP
    """

    def __init__(
        self,
        Q: npt.ArrayLike = 30.0,
        R: npt.ArrayLike = 1.0,
        *,
        max_inner_iterations: int = 100,
        tolerance: float = 1e-3,
        absolute_tolerance: float = 1e-4,
        stall_tolerance: float = 1e-3,
    ) -> None:
        if isinstance(max_inner_iterations, bool) or not int(max_inner_iterations) >= 1:
            raise ValueError(f"max_inner_iterations must be >= 1, got {max_inner_iterations!r}")
        if not (0.0 <= tolerance < 1.0):
            raise ValueError(f"tolerance must lie in [0, 1), got {tolerance!r}")
        if not absolute_tolerance >= 0:
            raise ValueError(f"absolute_tolerance must be >= 0, got {absolute_tolerance!r}")
        self.Q = Q
        self.R = R
        self.max_inner_iterations = int(max_inner_iterations)
        self.tolerance = float(tolerance)
        self.absolute_tolerance = float(absolute_tolerance)
        if not stall_tolerance >= 0:
            raise ValueError(f"stall_tolerance must be >= 0, got {stall_tolerance!r}")
        self.stall_tolerance = float(stall_tolerance)
        self.last_step: NewtonStep | None = None

    def solve(self, linearization: tuple[npt.ArrayLike, ...], e: npt.ArrayLike) -> NewtonStep:
        """Solve eq. (18) for :math:`\\Delta v_{k+1}` by norm-optimal ILC (19) on the model.

        Parameters
        ----------
        linearization : (A, B, C, D)
            The LTV system (16) along trial k (x(0) perturbation zero), see
            :class:`sim.ilc.StateSpace` for the shapes.
        e : (N, p) array
            Trial k's tracking error :math:`e_k = q^* - q_k`.
        """
        start = time.perf_counter()
        if len(linearization) != 4:
            raise ValueError("linearization must be (A, B, C, D)")
        e_arr = np.asarray(e, dtype=np.float64)
        if e_arr.ndim == 1:
            e_arr = e_arr[:, None]
        if not np.all(np.isfinite(e_arr)):
            raise ValueError("e must be finite")
        n, p = e_arr.shape
        a, b, c, d = linearization
        inner = _RecursiveNormOptimal(a, b, c, d, self.Q, self.R, n_samples=n)
        model: StateSpace = inner.model
        if p != model.n_outputs:
            raise ValueError(f"e has {p} channels, the model {model.n_outputs} outputs")
        norm0 = float(np.linalg.norm(e_arr))
        dv = np.zeros((n, model.n_inputs))
        residual = e_arr
        iterations = 0
        last = norm0
        for _ in range(self.max_inner_iterations):
            if self._converged(residual, norm0):
                break
            dv = inner.update(dv, residual)
            residual = e_arr - model.simulate(dv)
            iterations += 1
            now = float(np.linalg.norm(residual))
            if last - now < self.stall_tolerance * norm0:
                break
            last = now
        ratio = float(np.linalg.norm(residual) / norm0) if norm0 > 0 else 0.0
        return NewtonStep(
            dv=dv,
            inner_iterations=iterations,
            residual_ratio=ratio,
            seconds=time.perf_counter() - start,
        )

    def _converged(self, residual: FloatArray, norm0: float) -> bool:
        rms = np.sqrt(np.mean(residual**2, axis=0))
        return bool(
            float(np.linalg.norm(residual)) <= self.tolerance * norm0
            or np.all(rms <= self.absolute_tolerance)
        )

    def update(
        self,
        v: npt.ArrayLike,
        e: npt.ArrayLike,
        linearization: tuple[npt.ArrayLike, ...],
    ) -> FloatArray:
        """:math:`v_{k+1} = v_k + \\Delta v_{k+1}` (eq. 15 with (18) solved by (19))."""
        v_arr = np.asarray(v, dtype=np.float64)
        step = self.solve(linearization, e)
        dv = step.dv[:, 0] if v_arr.ndim == 1 else step.dv
        self.last_step = step
        return np.asarray(v_arr + dv)
