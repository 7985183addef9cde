"""Iterative learning control (ILC) update laws.

Every law maps the input used on trial k and the error recorded on it to the
input for trial k+1. Signals are sampled arrays of shape ``(N, m)`` (input) and
``(N, p)`` (error), time along the first axis.

References
----------
C. T. Freeman et al. 2012, paper 003 (docs/MODELS.md#sources): phase-lead ILC, eq. (9);
its 3-D use with the learning gain masked by ``diag{0, 1, 0, 0, 1}``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.linalg import toeplitz
from scipy.signal import butter, sosfiltfilt

__all__ = ["Adjoint", "NormOptimal", "PhaseLead", "StateSpace"]

FloatArray = npt.NDArray[np.float64]


class PhaseLead:
    """Phase-lead ILC, paper 003 eq. (9).

    .. math::

        u_{k+1}(t) = u_k(t) + L\\, M\\, e_k(t + \\lambda)

    i.e. :math:`v_{k+1}(z) = v_k(z) + L z^{\\lambda} e_k(z)`, with scalar gain
    :math:`L`, phase lead :math:`\\lambda` samples and an optional mask
    :math:`M` mapping the ``p`` error channels onto the ``m`` inputs (paper 003
    uses :math:`M = \\mathrm{diag}\\{0, 1, 0, 0, 1\\}` in 3-D). Past the end of
    the trial, :math:`e_k(t + \\lambda)` is the last error sample
    (``pad="edge"``) or zero (``pad="zero"``).

    Paper 003 notes that high frequencies can grow over many trials and that a
    noncausal zero-phase filter on the error or the input removes them. With
    ``cutoff_hz`` set, the shifted error is filtered forwards and backwards by a
    second-order Butterworth low-pass (zero phase) before it is added:
    :math:`u_{k+1} = u_k + L M\\, Q[e_k(\\cdot + \\lambda)](t)`.

    Parameters
    ----------
    gain : float
        Learning gain :math:`L >= 0`. The paper uses 0.2.
    lead : int
        Phase lead :math:`\\lambda >= 0` in samples. The paper uses 35 at 40 Hz.
    mask : array_like, optional
        ``(p,)`` diagonal (needs ``m == p``) or ``(m, p)`` matrix. ``None``
        means the identity.
    pad : {"edge", "zero"}
        How the shifted error is padded at the end of the trial.
    cutoff_hz : float, optional
        Cut-off of the zero-phase low-pass Q on the shifted error; ``None``
        (default) applies no filter, as in paper 003.
    sample_rate_hz : float
        Sample rate of the signals, Hz (40 in paper 003); used with ``cutoff_hz``.
    """

    def __init__(
        self,
        gain: float,
        lead: int,
        mask: npt.ArrayLike | None = None,
        *,
        pad: Literal["edge", "zero"] = "edge",
        cutoff_hz: float | None = None,
        sample_rate_hz: float = 40.0,
    ) -> None:
        if not gain >= 0:
            raise ValueError(f"gain must be >= 0, got {gain!r}")
        if not float(gain) < float("inf"):
            raise ValueError(f"gain must be finite, got {gain!r}")
        if isinstance(lead, bool) or int(lead) != lead or not lead >= 0:
            raise ValueError(f"lead must be a non-negative integer, got {lead!r}")
        if pad not in ("edge", "zero"):
            raise ValueError(f"pad must be 'edge' or 'zero', got {pad!r}")
        if not sample_rate_hz > 0:
            raise ValueError(f"sample_rate_hz must be > 0, got {sample_rate_hz!r}")
        if cutoff_hz is not None and not 0 < cutoff_hz < sample_rate_hz / 2:
            raise ValueError(f"cutoff_hz must lie in (0, {sample_rate_hz / 2}), got {cutoff_hz!r}")
        self.cutoff_hz = cutoff_hz
        self.sample_rate_hz = float(sample_rate_hz)
        self._sos = (
            None
            if cutoff_hz is None
            else butter(2, cutoff_hz, btype="low", fs=sample_rate_hz, output="sos")
        )
        self.gain = float(gain)
        self.lead = int(lead)
        self.pad = pad
        self.mask: FloatArray | None = None
        if mask is not None:
            arr = np.asarray(mask, dtype=np.float64)
            if arr.ndim not in (1, 2) or not np.all(np.isfinite(arr)):
                raise ValueError("mask must be a finite 1-D diagonal or 2-D matrix")
            self.mask = np.diag(arr) if arr.ndim == 1 else arr

    def shifted_error(self, e: npt.ArrayLike) -> FloatArray:
        """:math:`Q[e(t + \\lambda)]` with the end padded, shape ``(N, p)``."""
        err = np.asarray(e, dtype=np.float64)
        if err.ndim == 1:
            err = err[:, None]
        n = err.shape[0]
        if n == 0:
            return err.copy()
        lead = min(self.lead, n)
        fill = err[-1] if self.pad == "edge" else np.zeros(err.shape[1])
        tail = np.repeat(fill[None, :], lead, axis=0)
        shifted = np.concatenate([err[lead:], tail], axis=0)
        if self._sos is not None and n > 9:
            shifted = sosfiltfilt(self._sos, shifted, axis=0, padtype="odd", padlen=min(n - 1, 60))
        return np.asarray(shifted, dtype=np.float64)

    def update(self, u: npt.ArrayLike, e: npt.ArrayLike) -> FloatArray:
        """Return :math:`u_{k+1}` from trial k's input ``u`` (N, m) and error ``e`` (N, p).

        Raises
        ------
        ValueError
            On mismatched lengths or channel counts, or non-finite values.
        """
        u_arr = np.asarray(u, dtype=np.float64)
        e_arr = np.asarray(e, dtype=np.float64)
        squeeze = u_arr.ndim == 1
        if squeeze:
            u_arr = u_arr[:, None]
        if e_arr.ndim == 1:
            e_arr = e_arr[:, None]
        if u_arr.ndim != 2 or e_arr.ndim != 2:
            raise ValueError("u and e must be (N, m) and (N, p) arrays")
        if u_arr.shape[0] != e_arr.shape[0]:
            raise ValueError(f"u has {u_arr.shape[0]} samples but e has {e_arr.shape[0]}")
        if not (np.all(np.isfinite(u_arr)) and np.all(np.isfinite(e_arr))):
            raise ValueError("u and e must be finite")
        m, p = u_arr.shape[1], e_arr.shape[1]
        mask = self.mask if self.mask is not None else np.eye(p)
        if mask.shape != (m, p):
            raise ValueError(f"mask has shape {mask.shape}, need ({m}, {p})")
        u_next = u_arr + self.gain * self.shifted_error(e_arr) @ mask.T
        return u_next[:, 0] if squeeze else u_next


# --------------------------------------------------------------------- model-based laws


def _as_2d(x: npt.ArrayLike, name: str) -> tuple[FloatArray, bool]:
    arr = np.asarray(x, dtype=np.float64)
    squeeze = arr.ndim == 1
    if squeeze:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be an (N, channels) array")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr, squeeze


class StateSpace:
    """Discrete LTI or LTV system :math:`x(t+1) = A x + B u`, :math:`y = C x + D u`.

    The lifted map from the input sequence to the output sequence (x(0) = 0) is
    the block lower-triangular matrix :math:`G` with blocks :math:`D(i)` on the
    diagonal and :math:`C(i) A(i-1) \\cdots A(j+1) B(j)` below it.

    Parameters
    ----------
    A, B, C, D : array_like
        ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)`` for LTI, or with a leading
        time axis of length N for LTV (each may be either; at least one
        time-varying array fixes N).
    """

    def __init__(
        self, A: npt.ArrayLike, B: npt.ArrayLike, C: npt.ArrayLike, D: npt.ArrayLike
    ) -> None:
        mats = [np.asarray(x, dtype=np.float64) for x in (A, B, C, D)]
        for name, mat in zip("ABCD", mats, strict=True):
            if mat.ndim not in (2, 3) or not np.all(np.isfinite(mat)):
                raise ValueError(f"{name} must be a finite 2-D (LTI) or 3-D (LTV) array")
        lengths = {mat.shape[0] for mat in mats if mat.ndim == 3}
        if len(lengths) > 1:
            raise ValueError(f"time-varying matrices differ in length: {sorted(lengths)}")
        self.horizon: int | None = lengths.pop() if lengths else None
        a, b, c, d = (mat if mat.ndim == 3 else mat[None] for mat in mats)
        n, m, p = a.shape[-1], b.shape[-1], c.shape[-2]
        if a.shape[-2:] != (n, n) or b.shape[-2:] != (n, m):
            raise ValueError("A must be (n, n) and B (n, m)")
        if c.shape[-2:] != (p, n) or d.shape[-2:] != (p, m):
            raise ValueError("C must be (p, n) and D (p, m)")
        self._a, self._b, self._c, self._d = a, b, c, d
        self.n_states, self.n_inputs, self.n_outputs = n, m, p

    @property
    def time_varying(self) -> bool:
        return self.horizon is not None

    def at(self, t: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(A(t), B(t), C(t), D(t))``."""

        def pick(mat: FloatArray) -> FloatArray:
            return mat[t] if mat.shape[0] > 1 else mat[0]

        return pick(self._a), pick(self._b), pick(self._c), pick(self._d)

    def check_length(self, n: int) -> None:
        if self.horizon is not None and n != self.horizon:
            raise ValueError(f"signals have {n} samples but the LTV model has {self.horizon}")

    def simulate(self, u: npt.ArrayLike) -> FloatArray:
        """Output ``(N, p)`` for input ``(N, m)`` from x(0) = 0 (the lifted :math:`G u`)."""
        u_arr, _ = _as_2d(u, "u")
        self.check_length(u_arr.shape[0])
        x = np.zeros(self.n_states)
        y = np.zeros((u_arr.shape[0], self.n_outputs))
        for t in range(u_arr.shape[0]):
            a, b, c, d = self.at(t)
            y[t] = c @ x + d @ u_arr[t]
            x = a @ x + b @ u_arr[t]
        return y

    def adjoint(self, e: npt.ArrayLike) -> FloatArray:
        """The adjoint :math:`G^T e`, ``(N, m)``, by the backward (noncausal) recursion

        :math:`\\mu(t) = A^T(t+1) \\mu(t+1) + C^T(t+1) e(t+1)`, :math:`\\mu(N-1) = 0`,
        :math:`(G^T e)(t) = D^T(t) e(t) + B^T(t) \\mu(t)`.
        """
        e_arr, _ = _as_2d(e, "e")
        n = e_arr.shape[0]
        self.check_length(n)
        mu = np.zeros(self.n_states)
        out = np.zeros((n, self.n_inputs))
        for t in range(n - 1, -1, -1):
            a, b, c, d = self.at(t)
            out[t] = d.T @ e_arr[t] + b.T @ mu
            mu = a.T @ mu + c.T @ e_arr[t]
        return out

    def lifted(self, n: int) -> FloatArray:
        """The lifted matrix :math:`G` of size ``(n p, n m)`` (for tests and small n)."""
        self.check_length(n)
        m, p = self.n_inputs, self.n_outputs
        g = np.zeros((n * p, n * m))
        for j in range(n):
            for k in range(m):
                u = np.zeros((n, m))
                u[j, k] = 1.0
                g[:, j * m + k] = self.simulate(u).ravel()
        return g

    def markov(self, n: int) -> FloatArray:
        """LTI Markov parameters ``(n, p, m)``: :math:`D, CB, CAB, \\ldots`."""
        if self.time_varying:
            raise ValueError("Markov parameters are defined for LTI models only")
        a, b, c, d = self.at(0)
        out = np.zeros((n, self.n_outputs, self.n_inputs))
        out[0] = d
        x = b
        for k in range(1, n):
            out[k] = c @ x
            x = a @ x
        return out

    def hinf_norm(self, points: int = 4096) -> float:
        """LTI: :math:`\\sup_\\omega \\bar\\sigma(P(e^{j\\omega}))` on a frequency grid.

        An upper bound on the lifted :math:`\\|G\\|` for every trial length (the
        condition of paper 003's "monotonic convergence over all frequencies").
        """
        if self.time_varying:
            raise ValueError("the frequency response is defined for LTI models only")
        a, b, c, d = self.at(0)
        z = np.exp(1j * np.linspace(0.0, np.pi, points))
        eye = np.eye(self.n_states)
        resolvent = np.linalg.solve(
            z[:, None, None] * eye[None] - a[None], np.broadcast_to(b, (points, *b.shape))
        )
        resp = c[None] @ resolvent + d[None]
        gains = np.linalg.svd(resp, compute_uv=False)[:, 0]
        k = int(np.argmax(gains))
        # refine around the grid maximum
        lo, hi = np.pi * max(k - 1, 0) / (points - 1), np.pi * min(k + 1, points - 1) / (points - 1)
        zf = np.exp(1j * np.linspace(lo, hi, 257))
        res_f = np.linalg.solve(
            zf[:, None, None] * eye[None] - a[None], np.broadcast_to(b, (257, *b.shape))
        )
        fine = np.linalg.svd(c[None] @ res_f + d[None], compute_uv=False)[:, 0]
        return float(max(gains.max(), fine.max()))

    def operator_norm(self, n: int, iterations: int = 200, seed: int = 0) -> float:
        """Largest singular value of the lifted :math:`G`.

        LTI models of moderate size: exact, from the block-Toeplitz lifted matrix
        built from the Markov parameters; otherwise power iteration on
        :math:`G^T G`.
        """
        if not self.time_varying and n * max(self.n_inputs, self.n_outputs) <= 2000:
            h = self.markov(n)
            m, p = self.n_inputs, self.n_outputs
            if m == p == 1:
                g = toeplitz(h[:, 0, 0], np.zeros(n))
            else:
                g = np.zeros((n * p, n * m))
                for k in range(n):
                    for j in range(n - k):
                        g[(j + k) * p : (j + k + 1) * p, j * m : (j + 1) * m] = h[k]
            if g.shape[0] * g.shape[1] <= 90_000:
                return float(np.linalg.norm(g, 2))
            gram = g.T @ g  # power iteration on G^T G with matrix products
            v = np.random.default_rng(seed).standard_normal(gram.shape[0])
            lam = 0.0
            for _ in range(20 * iterations):
                w = gram @ v
                new = float(np.linalg.norm(w))
                v = w / (new or 1.0)
                if abs(new - lam) <= 1e-12 * max(new, 1.0):
                    break
                lam = new
            return float(np.sqrt(new))
        rng = np.random.default_rng(seed)
        u = rng.standard_normal((n, self.n_inputs))
        sigma = 0.0
        for _ in range(iterations):
            u /= np.linalg.norm(u) or 1.0
            w = self.adjoint(self.simulate(u))
            new = float(np.sqrt(np.linalg.norm(w)))
            u = w
            if abs(new - sigma) <= 1e-9 * max(new, 1.0):
                sigma = new
                break
            sigma = new
        return sigma


class Adjoint:
    """Adjoint ILC, paper 003 eq. (10).

    .. math::

        v_{k+1} = v_k + K\\, P^*(e_k)

    with :math:`P^*` the noncausal adjoint of the nominal (model) plant, here the
    transpose of its lifted matrix, computed by a backward recursion
    (:meth:`StateSpace.adjoint`). On the nominal plant the error evolves as
    :math:`e_{k+1} = (I - K P P^*) e_k`, which converges monotonically in the
    2-norm iff :math:`0 < K < 2 / \\|P\\|^2` (lifted norm); for LTI plants the
    check uses the frequency-response peak, a bound valid for every trial length.

    Parameters
    ----------
    plant : StateSpace or tuple
        Nominal plant ``P`` (or ``(A, B, C, D)``), discrete, LTI or LTV.
    gain : float
        Learning gain :math:`K > 0`. The paper uses 0.2.
    n_samples : int, optional
        Trial length; with it the gain is checked against the bound now,
        otherwise at the first update.

    Raises
    ------
    ValueError
        If ``K`` is not positive or violates :math:`K \\|P\\|^2 < 2`.
    """

    def __init__(
        self,
        plant: StateSpace | tuple[npt.ArrayLike, ...],
        gain: float,
        *,
        n_samples: int | None = None,
    ) -> None:
        if not gain > 0 or not float(gain) < float("inf"):
            raise ValueError(f"gain must be > 0 and finite, got {gain!r}")
        self.plant = plant if isinstance(plant, StateSpace) else StateSpace(*plant)
        self.gain = float(gain)
        self._checked: dict[int, float] = {}
        n = n_samples if n_samples is not None else self.plant.horizon
        if n is not None:
            self.check_gain(int(n))

    def gain_bound(self, n: int) -> float:
        """:math:`2 / \\|P\\|^2` for trials of ``n`` samples.

        LTI plants: with :math:`\\|P\\|` the peak gain of the frequency response
        (:meth:`StateSpace.hinf_norm`), which bounds the lifted norm for every
        trial length (slightly conservative); LTV plants: the lifted norm itself.
        """
        if n not in self._checked:
            if self.plant.time_varying or max(abs(np.linalg.eigvals(self.plant.at(0)[0]))) >= 1:
                norm = self.plant.operator_norm(n)
            else:
                norm = self.plant.hinf_norm()
            self._checked[n] = float("inf") if norm == 0 else 2.0 / norm**2
        return self._checked[n]

    def check_gain(self, n: int) -> None:
        bound = self.gain_bound(n)
        if not self.gain < bound:
            raise ValueError(
                f"adjoint ILC gain {self.gain:g} cannot converge monotonically on this plant: "
                f"need 0 < K < 2/||P||^2 = {bound:.4g}"
            )

    def update(self, u: npt.ArrayLike, e: npt.ArrayLike) -> FloatArray:
        """Return :math:`v_{k+1}` from ``u`` (N, m) and the error ``e`` (N, p)."""
        u_arr, squeeze = _as_2d(u, "u")
        e_arr, _ = _as_2d(e, "e")
        if u_arr.shape[0] != e_arr.shape[0]:
            raise ValueError(f"u has {u_arr.shape[0]} samples but e has {e_arr.shape[0]}")
        if u_arr.shape[1] != self.plant.n_inputs or e_arr.shape[1] != self.plant.n_outputs:
            raise ValueError("u and e do not match the plant's inputs and outputs")
        self.check_gain(u_arr.shape[0])
        u_next = u_arr + self.gain * self.plant.adjoint(e_arr)
        return u_next[:, 0] if squeeze else u_next


class NormOptimal:
    """Norm-optimal ILC, paper 003 (S7)-(S10) (Amann, Owens & Rogers 1996).

    Minimizes

    .. math::

        J_{k+1} = \\sum_t e_{k+1}^T Q e_{k+1} + (u_{k+1} - u_k)^T R (u_{k+1} - u_k)

    over :math:`u_{k+1}` for the model :math:`e_{k+1} = e_k - G (u_{k+1} - u_k)`,
    whose solution is the lifted
    :math:`u_{k+1} = u_k + (G^T Q G + R)^{-1} G^T Q e_k`. It is computed in
    O(N) as the finite-horizon LQ tracking problem of (S8)-(S10): the Riccati
    recursion (S10) (extended with the feedthrough ``D``) is solved once per
    trial length in the constructor or at first use; an update runs the
    backward predictive recursion (S9) on :math:`e_k` and the forward
    state-feedback law (S8) on the model's :math:`x_{k+1} - x_k`. Both are
    linear in :math:`e_k`, so for trials that are not too long
    (:attr:`MAX_OPERATOR_ENTRIES`) they are run once on every unit error and
    the update is then one matrix-vector product (:meth:`operator`).

    Works for LTI models (any N) and LTV models (``A`` etc. with a leading time
    axis; N fixed), e.g. the linearization along a trial in Newton-method ILC.

    Parameters
    ----------
    A, B, C, D : array_like
        Discrete model, see :class:`StateSpace`.
    Q, R : array_like
        Symmetric positive (semi-)definite ``(p, p)`` and positive definite
        ``(m, m)`` weights (scalars are multiplied by the identity).
    n_samples : int, optional
        Trial length to prepare the Riccati solution for now.
    """

    def __init__(
        self,
        A: npt.ArrayLike,
        B: npt.ArrayLike,
        C: npt.ArrayLike,
        D: npt.ArrayLike,
        Q: npt.ArrayLike,
        R: npt.ArrayLike,
        *,
        n_samples: int | None = None,
    ) -> None:
        self.model = StateSpace(A, B, C, D)
        p, m = self.model.n_outputs, self.model.n_inputs
        self.Q = self._weight(Q, p, "Q")
        self.R = self._weight(R, m, "R")
        if not np.all(np.linalg.eigvalsh(self.Q) >= -1e-12):
            raise ValueError("Q must be positive semi-definite")
        if not np.all(np.linalg.eigvalsh(self.R) > 0):
            raise ValueError("R must be positive definite")
        self._gains: dict[int, tuple[FloatArray, ...]] = {}
        self._operators: dict[int, FloatArray] = {}
        n = n_samples if n_samples is not None else self.model.horizon
        if n is not None:
            self._riccati(int(n))
            self.operator(int(n))

    @staticmethod
    def _weight(w: npt.ArrayLike, size: int, name: str) -> FloatArray:
        arr = np.asarray(w, dtype=np.float64)
        if arr.ndim == 0:
            arr = float(arr) * np.eye(size)
        if arr.shape != (size, size) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be a finite scalar or ({size}, {size}) matrix")
        if not np.allclose(arr, arr.T):
            raise ValueError(f"{name} must be symmetric")
        return arr

    def _riccati(self, n: int) -> tuple[FloatArray, ...]:
        """Backward Riccati recursion (S10); stores the per-sample gains."""
        cached = self._gains.get(n)
        if cached is not None:
            return cached
        self.model.check_length(n)
        mdl, q, r = self.model, self.Q, self.R
        ns, m, p = mdl.n_states, mdl.n_inputs, mdl.n_outputs
        fb = np.zeros((n, m, ns))  # state feedback K_t (S8)
        ff = np.zeros((n, m, p))  # H_uu^-1 D^T Q: feedforward from e(t)
        fs = np.zeros((n, m, ns))  # H_uu^-1 B^T: feedforward from xi(t+1)
        phi = np.zeros((n, ns, ns))  # xi(t) = phi_t xi(t+1) + psi_t e(t)  (S9)
        psi = np.zeros((n, ns, p))
        acl = np.zeros((n, ns, ns))
        bcl = np.zeros((n, ns, m))
        pk = np.zeros((ns, ns))
        for t in range(n - 1, -1, -1):
            a, b, c, d = mdl.at(t)
            h_uu = d.T @ q @ d + r + b.T @ pk @ b
            h_ux = d.T @ q @ c + b.T @ pk @ a
            inv = np.linalg.inv(h_uu)
            k_t = inv @ h_ux
            fb[t] = k_t
            ff[t] = inv @ d.T @ q
            fs[t] = inv @ b.T
            phi[t] = a.T - k_t.T @ b.T
            psi[t] = c.T @ q - k_t.T @ d.T @ q
            pk = c.T @ q @ c + a.T @ pk @ a - h_ux.T @ k_t
            pk = 0.5 * (pk + pk.T)
            acl[t] = a - b @ k_t
            bcl[t] = b
        gains = (fb, ff, fs, phi, psi, acl, bcl)
        self._gains[n] = gains
        return gains

    #: Trials up to this many lifted entries (N m x N p) get the update as one precomputed
    #: matrix (32 MB of float64); longer ones run the O(N) recursions on every update.
    MAX_OPERATOR_ENTRIES = 4_000_000

    def _apply(self, e: FloatArray) -> FloatArray:
        """(S9) backward and (S8) forward recursions for a batch of errors ``(N, p, B)``."""
        n = e.shape[0]
        fb, ff, fs, phi, psi, acl, bcl = self._riccati(n)
        ns, batch = self.model.n_states, e.shape[2]
        # (S9): xi(t) = phi_t xi(t+1) + psi_t e(t), xi(N) = 0; keep xi(t+1) for each t.
        xi_next = np.zeros((n, ns, batch))
        xi = np.zeros((ns, batch))
        for t in range(n - 1, -1, -1):
            xi_next[t] = xi
            xi = phi[t] @ xi + psi[t] @ e[t]
        kff = np.einsum("tmp,tpb->tmb", ff, e) + np.einsum("tms,tsb->tmb", fs, xi_next)
        # (S8): du(t) = -K_t dx(t) + kff(t), dx(t+1) = (A - B K_t) dx(t) + B kff(t).
        du = np.empty_like(kff)
        dx = np.zeros((ns, batch))
        for t in range(n):
            du[t] = kff[t] - fb[t] @ dx
            dx = acl[t] @ dx + bcl[t] @ kff[t]
        return du

    def operator(self, n: int) -> FloatArray | None:
        """The lifted update :math:`(G^T Q G + R)^{-1} G^T Q` as an ``(N m, N p)`` matrix.

        Computed once per trial length by running the recursions on every unit
        error (so it is exactly what :meth:`update` would do), or ``None`` when
        it would exceed :attr:`MAX_OPERATOR_ENTRIES`.
        """
        m, p = self.model.n_inputs, self.model.n_outputs
        if (n * m) * (n * p) > self.MAX_OPERATOR_ENTRIES:
            return None
        cached = self._operators.get(n)
        if cached is None:
            eye = np.eye(n * p).reshape(n, p, n * p)
            cached = self._apply(eye).reshape(n * m, n * p)
            self._operators[n] = cached
        return cached

    def update(self, u: npt.ArrayLike, e: npt.ArrayLike) -> FloatArray:
        """Return :math:`u_{k+1}` from trial k's input ``u`` (N, m) and error ``e`` (N, p).

        Equals :math:`u_k + (G^T Q G + R)^{-1} G^T Q e_k` for the lifted model
        :math:`G` (x(0) identical on every trial).
        """
        u_arr, squeeze = _as_2d(u, "u")
        e_arr, _ = _as_2d(e, "e")
        n = u_arr.shape[0]
        if e_arr.shape[0] != n:
            raise ValueError(f"u has {n} samples but e has {e_arr.shape[0]}")
        if u_arr.shape[1] != self.model.n_inputs or e_arr.shape[1] != self.model.n_outputs:
            raise ValueError("u and e do not match the model's inputs and outputs")
        op = self.operator(n)
        if op is not None:
            du = (op @ e_arr.ravel()).reshape(n, self.model.n_inputs)
        else:
            du = self._apply(e_arr[:, :, None])[:, :, 0]
        u_next = u_arr + du
        return u_next[:, 0] if squeeze else u_next
