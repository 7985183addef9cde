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
inner iteration), here with the same algebra arranged for numpy:

- the Riccati recursion (S10) is the only loop over samples: per sample one product
  :math:`[A\\; B]^T P [A\\; B]` (it holds :math:`A^T P A`, :math:`B^T P A` and
  :math:`B^T P B`), the ``m x m`` inverse written out for one or two inputs, and
  ``np.dot`` (less call overhead than ``@`` on 16 x 18 matrices); the feedforward
  gains and the closed-loop matrices are computed for all samples at once afterwards;
- the recursions and the model's own simulation, all linear in the state, are each
  one banded triangular solve: every recursion :math:`z(t+1) = M(t) z(t) + r(t)` is
  the block-bidiagonal system :math:`z(t+1) - M(t) z(t) = r(t)`, of bandwidth
  ``2 n - 1`` for ``n`` states, solved by LAPACK's ``dtbtrs`` in one call instead of
  N small products from Python. The backward recursion (S9) runs on
  :math:`\\phi_t = (A_t - B_t K_t)^T`, so it is the transposed solve of the closed
  loop's band, which (S8) uses too: one band per update for both.

The results equal the sample-by-sample recursions of :class:`sim.ilc.NormOptimal` up
to rounding (the summation order differs): every gain and the update within
:data:`EQUALITY_RTOL` of its largest entry, with the same number of inner iterations
(measured: about 1e-14; ``tests/sim/test_ilc_newton_structured.py`` on the issue's
size, a 20 s, 40 Hz exo3d_fes trial, and on random LTV models).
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

#: The structured solve equals the sample-by-sample recursions of
#: :class:`sim.ilc.NormOptimal` within this much of the largest entry of each gain and
#: of the update (they differ only in rounding; measured: about 1e-14).
EQUALITY_RTOL = 1e-9


def _lower_band(m: FloatArray) -> FloatArray:
    """LAPACK band storage of the block-bidiagonal lower matrix ``I - subdiag(m)``.

    ``m`` is ``(N, n, n)``; the matrix has ``N + 1`` blocks of ``n`` rows and
    columns, identity diagonal blocks and ``-m[t]`` in block ``(t + 1, t)``: the
    forward recursion ``z(t+1) = m[t] z(t) + r(t)``. Band width ``kd = 2 n - 1``.
    Its first ``N n`` columns are the same system on ``N`` blocks without ``m[N-1]``
    (band entries below the last row are never read): ``[:, : N n]`` is
    ``z(t+1) = m[t] z(t) + r`` for ``t < N - 1``, and ``[:, n :]`` is
    ``z(t+1) = m[t+1] z(t) + r``, whose transpose is the backward recursion
    ``z(t) = m[t+1]^T z(t+1) + r``.

    Built in LAPACK's (Fortran) order with one strided copy: in the flattened
    band, entry ``(row n + r - c, column t n + c)`` holding ``M[(t+1) n + r, t n + c]``
    lies at ``n + 2 n^2 t + (2 n - 1) c + r``, a regular grid over ``(t, c, r)``.
    """
    steps, n, _ = m.shape
    size = (steps + 1) * n
    ab = np.zeros((2 * n, size), order="F")
    ab[0] = 1.0
    flat = ab.reshape(-1, order="F")  # a view (Fortran order throughout)
    item = flat.itemsize
    grid = np.lib.stride_tricks.as_strided(
        flat[n:],
        shape=(steps, n, n),
        strides=(2 * n * n * item, (2 * n - 1) * item, item),
        writeable=True,
    )
    np.negative(m.transpose(0, 2, 1), out=grid)  # grid[t, c, r] = -m[t, r, c]
    return ab


def _solve_band(ab: FloatArray, rhs: FloatArray, transpose: bool = False) -> FloatArray:
    """Solve ``L z = rhs`` (or ``L^T z = rhs``) for a lower band ``L`` with unit diagonal."""
    x, info = dtbtrs(ab, rhs, uplo=b"L", trans=b"T" if transpose else b"N")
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
        self._bands: dict[int, tuple[FloatArray, FloatArray]] = {}
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        #: D = 0 (the exo's model: the input acts one period later): no feedthrough terms
        self._feedthrough = bool(np.any(self.model._d))

    def _riccati(self, n: int) -> tuple[FloatArray, ...]:
        """(S10) as in :class:`sim.ilc.NormOptimal`, with only the recursion in the loop.

        One step of the loop is two small products: with :math:`G_t = [A_t\\; B_t]`,
        :math:`G_t^T P G_t` holds :math:`A^T P A`, :math:`B^T P A` and :math:`B^T P B`
        at once, and the ``m x m`` inverse of a one- or two-input model is written out
        (its matrix is :math:`R + \\dots`, positive definite). What does not feed the
        recursion (the feedforward gains, the closed-loop matrices) is computed for
        every sample at once afterwards.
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
        # the output terms D^T Q D + R, D^T Q C, C^T Q C: once when C and D are LTI
        c_t, d_t = mdl._c.transpose(0, 2, 1), mdl._d.transpose(0, 2, 1)
        dqd_v, dqc_v, cqc_v = d_t @ q @ mdl._d + r, d_t @ q @ mdl._c, c_t @ q @ mdl._c
        lti_out = dqd_v.shape[0] == 1 and dqc_v.shape[0] == 1 and cqc_v.shape[0] == 1
        # G_t = [A_t B_t] (ns, ns + m), and the constant terms of G_t^T P G_t + W_t
        g_all = np.concatenate((a_all, b_all), axis=2)
        g_l = list(g_all)
        # 0.5 G_t^T (contiguous): the loop carries 2 P = P' + P'^T, the symmetrized
        # P' times two, and the exact factor 0.5 is applied inside the product
        half_gt_l = list(np.ascontiguousarray(0.5 * g_all.transpose(0, 2, 1)))
        w = np.zeros((max(len(dqd_v), len(dqc_v), len(cqc_v)), ns + m, ns + m))
        w[:, :ns, :ns] = cqc_v
        w[:, ns:, :ns] = dqc_v
        w[:, :ns, ns:] = dqc_v.transpose(0, 2, 1)
        w[:, ns:, ns:] = dqd_v
        w_l = [w[0]] * n if lti_out else list(np.broadcast_to(w, (n, *w.shape[1:])))
        fb_l: list[FloatArray] = [w[0]] * n
        inv_l: list[FloatArray] = [w[0]] * n
        dot = np.dot  # less call overhead than matmul on these small matrices
        pk2 = np.zeros((ns, ns))
        for t in range(n - 1, -1, -1):
            h = dot(half_gt_l[t], dot(pk2, g_l[t]))
            h += w_l[t]  # [[H_xx, H_ux^T], [H_ux, H_uu]]
            h_ux = h[ns:, :ns]
            if m == 2:
                (s00, s01), (s10, s11) = h[ns:, ns:].tolist()
                k = 1.0 / (s00 * s11 - s01 * s10)
                inv = np.array(((s11 * k, -s01 * k), (-s10 * k, s00 * k)))
            else:
                inv = np.linalg.inv(h[ns:, ns:])
            k_t = dot(inv, h_ux)
            fb_l[t] = k_t
            inv_l[t] = inv
            pk = h[:ns, :ns]
            pk -= dot(h_ux.T, k_t)
            pk2 = pk + pk.T
        fb, inv_all = np.array(fb_l), np.array(inv_l)
        bt = b_all.transpose(0, 2, 1)
        dtq = d_all.transpose(0, 2, 1) @ q
        ff = inv_all @ dtq
        fs = inv_all @ bt
        psi = c_all.transpose(0, 2, 1) @ q - fb.transpose(0, 2, 1) @ dtq
        acl = a_all - b_all @ fb
        phi = acl.transpose(0, 2, 1)  # A^T - K^T B^T
        bcl = np.array(b_all)
        gains = (fb, ff, fs, phi, psi, acl, bcl)
        self._gains[n] = gains
        return gains

    def _band(self, n: int) -> tuple[FloatArray, FloatArray]:
        """The band matrices of the closed loop and of the model for ``n`` samples (cached).

        (S8) is the closed loop's band ``[:, : n ns]``, (S9) the transpose of
        ``[:, ns :]`` (:math:`\\phi_t = A_t^T - K_t^T B_t^T = (A_t - B_t K_t)^T`).
        """
        cached = self._bands.get(n)
        if cached is None:
            acl = self._riccati(n)[5]
            a = np.broadcast_to(self.model._a, (n, *self.model._a.shape[1:]))
            cached = (_lower_band(acl), _lower_band(a[:-1]))
            self._bands[n] = cached
        return cached

    def _apply(self, e: FloatArray) -> FloatArray:
        """(S9) and (S8) as :meth:`sim.ilc.NormOptimal._apply`, each one banded solve."""
        n, _, batch = e.shape
        fb, ff, fs, _, psi, _, bcl = self._riccati(n)
        ns = self.model.n_states
        band, _ = self._band(n)
        # xi_next(t) = xi(t+1): xi_next(N-1) = 0,
        # xi_next(t) = phi_{t+1} xi_next(t+1) + psi_{t+1} e(t+1)
        rhs = np.zeros((n, ns, batch))
        rhs[:-1] = psi[1:] @ e[1:]
        xi_next = _solve_band(band[:, ns:], rhs.reshape(n * ns, batch), transpose=True)
        kff = fs @ xi_next.reshape(n, ns, batch)
        if self._feedthrough:
            kff += ff @ e
        # dx(0) = 0, dx(t+1) = acl_t dx(t) + bcl_t kff(t); du(t) = kff(t) - K_t dx(t)
        rhs = np.zeros((n, ns, batch))
        rhs[1:] = bcl[:-1] @ kff[:-1]
        dx = _solve_band(band[:, : n * ns], rhs.reshape(n * ns, batch)).reshape(n, ns, batch)
        return np.asarray(kff - fb @ dx)

    def simulate(self, u: FloatArray) -> FloatArray:
        """The model's output for ``u`` (N, m) from x(0) = 0, as ``StateSpace.simulate``."""
        n = u.shape[0]
        mdl = self.model
        _, band = self._band(n)
        b = np.broadcast_to(mdl._b, (n, *mdl._b.shape[1:]))
        rhs = np.zeros((n, mdl.n_states))
        rhs[1:] = (b[:-1] @ u[:-1, :, None])[:, :, 0]
        x = _solve_band(band, rhs.reshape(-1, 1)).reshape(n, mdl.n_states)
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
