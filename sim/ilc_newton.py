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
inner iteration). Here those recursions and the model's own simulation, all
linear in the state, are each one banded triangular solve: every recursion
:math:`z(t+1) = M(t) z(t) + r(t)` is the block-bidiagonal system
:math:`z(t+1) - M(t) z(t) = r(t)`, of bandwidth ``2 n - 1`` for ``n`` states, solved
by LAPACK's ``dtbtrs`` in one call instead of N small products from Python. The
results equal the sample-by-sample recursions up to rounding (the summation order
differs): within :data:`EQUALITY_RTOL` of the update's size, which the tests check
on the station's own linearization.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg.lapack import dtbtrs

from sim.ilc import NormOptimal, StateSpace

__all__ = ["EQUALITY_RTOL", "NewtonILC", "NewtonStep"]

FloatArray = npt.NDArray[np.float64]

#: The banded solves equal the sample-by-sample recursions within this much of the
#: update's largest entry (they differ only in rounding; measured: about 1e-13).
EQUALITY_RTOL = 1e-9


def _bidiagonal_band(m: FloatArray, lower: bool) -> FloatArray:
    """LAPACK band storage of the block-bidiagonal matrix with identity diagonal blocks.

    ``m`` is ``(N - 1, n, n)``. Lower (``lower``): block ``(t + 1, t)`` is ``-m[t]``,
    the forward recursion ``z(t+1) = m[t] z(t) + r``. Upper: block ``(t, t + 1)`` is
    ``-m[t]``, the backward recursion ``z(t) = m[t] z(t+1) + r``.
    """
    steps, n, _ = m.shape
    size = (steps + 1) * n
    kd = 2 * n - 1
    ab = np.zeros((kd + 1, size))
    rows, cols = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    t = np.arange(steps)[:, None, None]
    if lower:  # ab[i - j, j] = M[i, j]
        i, j = (t + 1) * n + rows, t * n + cols
        ab[0] = 1.0
        ab[i - j, j] = -m
    else:  # ab[kd + i - j, j] = M[i, j]
        i, j = t * n + rows, (t + 1) * n + cols
        ab[kd] = 1.0
        ab[kd + i - j, j] = -m
    return np.asfortranarray(ab)  # LAPACK's order: no copy on every solve


def _solve_band(ab: FloatArray, rhs: FloatArray, lower: bool) -> FloatArray:
    x, info = dtbtrs(ab, rhs, uplo=b"L" if lower else b"U")
    if info != 0:  # the diagonal is the identity: never singular
        raise RuntimeError(f"dtbtrs failed (info {info})")
    return np.asarray(x)


class _RecursiveNormOptimal(NormOptimal):
    """:class:`sim.ilc.NormOptimal` without the precomputed lifted operator.

    The LTV model changes every trial, so building the ``(N m, N p)`` operator
    (worth it for an LTI model used over many trials) would cost more than the
    few inner iterations it speeds up; every update runs the O(N) recursions.
    """

    MAX_OPERATOR_ENTRIES = 0

    def __init__(self, *args: object, **kwargs: object) -> None:
        self._bands: dict[int, tuple[FloatArray, ...]] = {}
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        #: D = 0 (the exo's model: the input acts one period later): no feedthrough terms
        self._feedthrough = bool(np.any(self.model._d))

    def _riccati(self, n: int) -> tuple[FloatArray, ...]:
        """(S10) as in :class:`sim.ilc.NormOptimal`, with only the recursion in the loop.

        What does not feed the recursion (the feedforward gains, the closed-loop
        matrices) is computed for every sample at once afterwards.
        """
        cached = self._gains.get(n)
        if cached is not None:
            return cached
        mdl, q, r = self.model, self.Q, self.R
        mdl.check_length(n)
        ns, m = mdl.n_states, mdl.n_inputs
        a_all, b_all, c_all, d_all = (
            np.broadcast_to(x, (n, *x.shape[1:])) for x in (mdl._a, mdl._b, mdl._c, mdl._d)
        )
        fb = np.zeros((n, m, ns))
        inv_all = np.zeros((n, m, m))
        pk = np.zeros((ns, ns))
        lti_out = mdl._c.shape[0] == 1 and mdl._d.shape[0] == 1
        if lti_out:
            c0, d0 = mdl._c[0], mdl._d[0]
            dqd, dqc, cqc = d0.T @ q @ d0 + r, d0.T @ q @ c0, c0.T @ q @ c0
        for t in range(n - 1, -1, -1):
            a, b = a_all[t], b_all[t]
            if not lti_out:
                c, d = c_all[t], d_all[t]
                dqd, dqc, cqc = d.T @ q @ d + r, d.T @ q @ c, c.T @ q @ c
            bp = b.T @ pk
            h_ux = dqc + bp @ a
            inv = np.linalg.inv(dqd + bp @ b)
            k_t = inv @ h_ux
            fb[t] = k_t
            inv_all[t] = inv
            pk = cqc + a.T @ pk @ a - h_ux.T @ k_t
            pk = 0.5 * (pk + pk.T)
        bt = b_all.transpose(0, 2, 1)
        dtq = d_all.transpose(0, 2, 1) @ q
        ff = inv_all @ dtq
        fs = inv_all @ bt
        phi = a_all.transpose(0, 2, 1) - fb.transpose(0, 2, 1) @ bt
        psi = c_all.transpose(0, 2, 1) @ q - fb.transpose(0, 2, 1) @ dtq
        acl = a_all - b_all @ fb
        bcl = np.array(b_all)
        gains = (fb, ff, fs, phi, psi, acl, bcl)
        self._gains[n] = gains
        return gains

    def _band(self, n: int) -> tuple[FloatArray, ...]:
        """The band matrices of the three recursions for ``n`` samples (cached)."""
        cached = self._bands.get(n)
        if cached is None:
            _, _, _, phi, _, acl, _ = self._riccati(n)
            a = np.broadcast_to(self.model._a, (n, *self.model._a.shape[1:]))
            cached = (
                _bidiagonal_band(phi[1:], lower=False),  # (S9)
                _bidiagonal_band(acl[:-1], lower=True),  # (S8)
                _bidiagonal_band(a[:-1], lower=True),  # the model
            )
            self._bands[n] = cached
        return cached

    def _apply(self, e: FloatArray) -> FloatArray:
        """(S9) and (S8) as :meth:`sim.ilc.NormOptimal._apply`, each one banded solve."""
        n, _, batch = e.shape
        fb, ff, fs, _, psi, _, bcl = self._riccati(n)
        ns = self.model.n_states
        back, fwd, _ = self._band(n)
        # xi_next(t) = xi(t+1): xi_next(N-1) = 0,
        # xi_next(t) = phi_{t+1} xi_next(t+1) + psi_{t+1} e(t+1)
        rhs = np.zeros((n, ns, batch))
        rhs[:-1] = psi[1:] @ e[1:]
        xi_next = _solve_band(back, rhs.reshape(n * ns, batch), lower=False).reshape(n, ns, batch)
        kff = fs @ xi_next
        if self._feedthrough:
            kff += ff @ e
        # dx(0) = 0, dx(t+1) = acl_t dx(t) + bcl_t kff(t); du(t) = kff(t) - K_t dx(t)
        rhs = np.zeros((n, ns, batch))
        rhs[1:] = bcl[:-1] @ kff[:-1]
        dx = _solve_band(fwd, rhs.reshape(n * ns, batch), lower=True).reshape(n, ns, batch)
        return np.asarray(kff - fb @ dx)

    def simulate(self, u: FloatArray) -> FloatArray:
        """The model's output for ``u`` (N, m) from x(0) = 0, as ``StateSpace.simulate``."""
        n = u.shape[0]
        mdl = self.model
        _, _, band = self._band(n)
        b = np.broadcast_to(mdl._b, (n, *mdl._b.shape[1:]))
        rhs = np.zeros((n, mdl.n_states))
        rhs[1:] = (b[:-1] @ u[:-1, :, None])[:, :, 0]
        x = _solve_band(band, rhs.reshape(-1, 1), lower=True).reshape(n, mdl.n_states)
        lti_c = mdl._c.shape[0] == 1
        y = x @ mdl._c[0].T if lti_c else (mdl._c @ x[:, :, None])[:, :, 0]
        if self._feedthrough:
            d = np.broadcast_to(mdl._d, (n, *mdl._d.shape[1:]))
            y = y + (d @ u[:, :, None])[:, :, 0]
        return np.asarray(y)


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
            residual = e_arr - inner.simulate(dv)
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
