"""Hammerstein model of an electrically stimulated muscle (paper 003, eq. (5)).

A static isometric recruitment curve (IRC) maps pulse width to normalised
activation; linear activation dynamics (LAD) with a transport delay filter it;
the output is scaled by the peak torque. This first version leaves out the
angle/velocity factor ``F_m`` and the passive term ``F_s`` of eq. (5) (taken as
1 and 0), fatigue and spasticity.

References
----------
Freeman et al., paper 003 in ``shared/seeds``: Hammerstein structure, eq. (5);
LAD ``wn^2 / (s + wn)^2``. Baratta & Solomonow (1990): double poles at
1.55-2.8 Hz with 8-17 ms transport delay.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

__all__ = ["HammersteinMuscle"]

FloatArray = npt.NDArray[np.float64]

MAX_PULSE_WIDTH_US = 300.0
#: Default LAD natural frequency, rad/s. Paper 003 quotes 2.7 rad/s for the
#: Southampton upper-limb models; with it the 40 Hz PD loop through the muscle is
#: too slow for 2-10 s reaches, so the default is the lower end of Baratta &
#: Solomonow's cat-muscle double poles (1.55 Hz = 9.7 rad/s).
DEFAULT_NATURAL_FREQUENCY_RAD_S = 2.0 * math.pi * 1.55


class HammersteinMuscle:
    """IRC -> transport delay -> critically damped second-order LAD -> torque.

    The IRC is a cubic smoothstep between a threshold and a saturation pulse
    width,

    .. math::

        w(u) = x^2 (3 - 2x), \\quad
        x = \\operatorname{clip}\\left(\\frac{u - u_{th}}{u_{sat} - u_{th}}, 0, 1\\right),

    which is smooth at both ends and has the closed-form inverse
    :math:`x = 1/2 - \\sin(\\arcsin(1 - 2w)/3)`. The LAD is
    :math:`\\omega_n^2 / (s + \\omega_n)^2` (paper 003) driven by
    :math:`w(t - T_d)`; it is integrated exactly for piecewise-constant input
    (matrix exponential), and :meth:`step` returns the torque averaged over the
    step, the zero-order-hold value to apply to the plant for that period.

    Parameters
    ----------
    peak_torque_nm : float
        Torque at full activation, Nm.
    threshold_us, saturation_us : float
        IRC threshold and saturation pulse widths, us.
    natural_frequency_rad_s : float
        LAD natural frequency :math:`\\omega_n`, rad/s.
    delay_s : float
        Transport delay :math:`T_d`, s.
    """

    def __init__(
        self,
        peak_torque_nm: float,
        *,
        threshold_us: float = 40.0,
        saturation_us: float = 250.0,
        natural_frequency_rad_s: float = DEFAULT_NATURAL_FREQUENCY_RAD_S,
        delay_s: float = 0.02,
    ) -> None:
        if not peak_torque_nm > 0:
            raise ValueError(f"peak_torque_nm must be > 0, got {peak_torque_nm!r}")
        if not 0 <= threshold_us < saturation_us <= MAX_PULSE_WIDTH_US:
            raise ValueError("need 0 <= threshold_us < saturation_us <= 300")
        if not natural_frequency_rad_s > 0:
            raise ValueError("natural_frequency_rad_s must be > 0")
        if not delay_s >= 0:
            raise ValueError(f"delay_s must be >= 0, got {delay_s!r}")
        self.peak_torque_nm = float(peak_torque_nm)
        self.threshold_us = float(threshold_us)
        self.saturation_us = float(saturation_us)
        self.natural_frequency_rad_s = float(natural_frequency_rad_s)
        self.delay_s = float(delay_s)
        wn = self.natural_frequency_rad_s
        # Augmented state [activation, activation rate, integral of activation].
        self._a = np.array([[0.0, 1.0, 0.0], [-(wn**2), -2.0 * wn, 0.0], [1.0, 0.0, 0.0]])
        self._b = np.array([0.0, wn**2, 0.0])
        self._cache: dict[float, tuple[FloatArray, FloatArray]] = {}
        self.reset()

    def reset(self) -> None:
        """Zero the activation, its input and the delay line."""
        self._x = np.zeros(3)
        self._t = 0.0
        self._w_active = 0.0
        self._pending: deque[tuple[float, float]] = deque()

    @property
    def activation(self) -> float:
        """Current LAD output, normalised activation 0..1."""
        return float(self._x[0])

    def recruitment(self, pulse_width_us: npt.ArrayLike) -> FloatArray:
        """IRC: pulse width (us) -> normalised activation in [0, 1]."""
        u = np.asarray(pulse_width_us, dtype=np.float64)
        x = np.clip((u - self.threshold_us) / (self.saturation_us - self.threshold_us), 0.0, 1.0)
        return np.asarray(x * x * (3.0 - 2.0 * x), dtype=np.float64)

    def inverse_recruitment(self, activation: npt.ArrayLike) -> FloatArray:
        """Inverse IRC: activation -> the smallest pulse width (us) that gives it.

        Activation <= 0 maps to 0 us (no stimulation), >= 1 to the saturation
        pulse width.
        """
        w = np.clip(np.asarray(activation, dtype=np.float64), 0.0, 1.0)
        x = 0.5 - np.sin(np.arcsin(1.0 - 2.0 * w) / 3.0)
        pw = self.threshold_us + x * (self.saturation_us - self.threshold_us)
        return np.asarray(np.where(w > 0.0, pw, 0.0), dtype=np.float64)

    def _transition(self, h: float) -> tuple[FloatArray, FloatArray]:
        key = round(h, 9)
        cached = self._cache.get(key)
        if cached is None:
            big = np.zeros((4, 4))
            big[:3, :3] = self._a
            big[:3, 3] = self._b
            e = expm(big * h)
            cached = (e[:3, :3].copy(), e[:3, 3].copy())
            if len(self._cache) < 64:
                self._cache[key] = cached
        return cached

    def _advance(self, h: float) -> None:
        if h <= 0.0:
            return
        phi, gamma = self._transition(h)
        self._x = phi @ self._x + gamma * self._w_active

    def step(self, pulse_width_us: float, dt: float) -> float:
        """Apply ``pulse_width_us`` for ``dt`` seconds; return the mean torque, Nm.

        Parameters
        ----------
        pulse_width_us : float
            Stimulation pulse width for this period (negative or NaN is treated
            as 0; the safety supervisor is what limits it).
        dt : float
            Period length, s.
        """
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        pw = float(pulse_width_us) if pulse_width_us > 0 else 0.0
        w = float(self.recruitment(pw))
        self._pending.append((self._t + self.delay_s, w))
        t_end = self._t + dt
        z0 = self._x[2]
        t = self._t
        while self._pending and self._pending[0][0] <= t_end + 1e-12:
            t_switch, w_next = self._pending.popleft()
            self._advance(t_switch - t)
            t = max(t, t_switch)
            self._w_active = w_next
        self._advance(t_end - t)
        self._t = t_end
        mean_activation = (self._x[2] - z0) / dt
        return self.peak_torque_nm * float(np.clip(mean_activation, 0.0, 1.0))
