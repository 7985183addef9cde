"""Iterative learning control (ILC) update laws.

Every law maps the input used on trial k and the error recorded on it to the
input for trial k+1. Signals are sampled arrays of shape ``(N, m)`` (input) and
``(N, p)`` (error), time along the first axis.

References
----------
C. T. Freeman et al., paper 003 in ``shared/seeds``: phase-lead ILC, eq. (9);
its 3-D use with the learning gain masked by ``diag{0, 1, 0, 0, 1}``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.signal import butter, sosfiltfilt

__all__ = ["PhaseLead"]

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
