"""Hammerstein model of an electrically stimulated muscle (paper 003, eq. (5)).

A static isometric recruitment curve (IRC) maps pulse width to normalised
activation; linear activation dynamics (LAD) with a transport delay filter it;
the output is scaled by the peak torque, by the multiplicative angle/velocity
factor ``F_m`` of eq. (5) (when the joint state is given to :meth:`step`) and by
the muscle's fitness under fatigue (Riener & Veltink 1998, when enabled). The
passive joint torque ``F_s`` of eq. (5) and a velocity-dependent spastic stretch
reflex (Feng & Mak 2002) are separate, so a plant can apply them to the joint
whether or not the muscle is stimulated.

References
----------
Freeman et al. 2012, paper 003 (docs/MODELS.md#sources): Hammerstein structure, eq. (5);
LAD ``wn^2 / (s + wn)^2``. Baratta & Solomonow (1990): double poles at
1.55-2.8 Hz with 8-17 ms transport delay. Riener & Veltink (1998): fitness
``mu' = (mu_min - mu) a / T_fat + (1 - mu)(1 - a) / T_rec``. Feng & Mak (2002):
velocity-dependent stretch reflex with a lowered threshold in spastic muscle.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

__all__ = [
    "FatigueModel",
    "ForceLengthVelocity",
    "HammersteinMuscle",
    "PassiveJoint",
    "SpasticReflex",
]

FloatArray = npt.NDArray[np.float64]

MAX_PULSE_WIDTH_US = 300.0
#: Forms of the isometric recruitment curve (:class:`HammersteinMuscle`).
RECRUITMENT_SHAPES: tuple[str, ...] = ("smoothstep", "logistic")
#: Default LAD natural frequency, rad/s. Paper 003 quotes 2.7 rad/s for the
#: Southampton upper-limb models; with it the 40 Hz PD loop through the muscle is
#: too slow for 2-10 s reaches, so the default is the lower end of Baratta &
#: Solomonow's cat-muscle double poles (1.55 Hz = 9.7 rad/s).
DEFAULT_NATURAL_FREQUENCY_RAD_S = 2.0 * math.pi * 1.55


@dataclass(frozen=True)
class ForceLengthVelocity:
    """Multiplicative angle and velocity factor :math:`F_m` of eq. (5).

    .. math::

        F_m = \\exp\\left(-\\left(\\frac{\\vartheta - \\vartheta_{opt}}{w}\\right)^2\\right)
              \\cdot \\frac{1 - v / v_{max}}{1 + v / (k\\, v_{max})}

    a Gaussian force-length curve of the joint angle and Hill's hyperbolic
    force-velocity relation in the muscle's shortening velocity ``v`` (rad/s,
    positive = the joint moves the way the muscle pulls), clipped to
    ``[0, f_ecc]`` (eccentric enhancement up to ``f_ecc``).

    Parameters
    ----------
    optimal_angle_rad, width_rad : float
        Angle of peak active torque and the curve's width, rad.
    max_velocity_rad_s : float
        Shortening velocity at which the muscle produces no torque, rad/s.
    curvature : float
        Hill's ``k`` (a/F0), dimensionless.
    eccentric_max : float
        Largest factor while the muscle is lengthened.
    """

    optimal_angle_rad: float = 1.6
    width_rad: float = 1.4
    max_velocity_rad_s: float = 12.0
    curvature: float = 0.25
    eccentric_max: float = 1.3

    def __post_init__(self) -> None:
        for name in ("width_rad", "max_velocity_rad_s", "curvature", "eccentric_max"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")

    def __call__(self, angle_rad: float, shortening_velocity_rad_s: float) -> float:
        x = (angle_rad - self.optimal_angle_rad) / self.width_rad
        f_l = math.exp(-x * x)
        v = shortening_velocity_rad_s / self.max_velocity_rad_s
        if v >= 0:
            f_v = max(0.0, (1.0 - v) / (1.0 + v / self.curvature))
        else:
            f_v = min(self.eccentric_max, 1.0 - (self.eccentric_max - 1.0) * math.tanh(5.0 * v))
        return float(f_l * f_v)

    def array(
        self, angle_rad: npt.ArrayLike, shortening_velocity_rad_s: npt.ArrayLike
    ) -> npt.NDArray[np.float64]:
        """:meth:`__call__` elementwise over arrays of the same shape, the same floats.

        The arithmetic is numpy's (IEEE, elementwise, the same operations in the
        same order); ``exp`` and ``tanh`` are :mod:`math`'s, element by element,
        because numpy's SIMD versions may differ from them in the last bit.
        """
        angle = np.asarray(angle_rad, dtype=np.float64)
        rate = np.asarray(shortening_velocity_rad_s, dtype=np.float64)
        if angle.shape != rate.shape:
            raise ValueError("angle_rad and shortening_velocity_rad_s must have the same shape")
        x = (angle - self.optimal_angle_rad) / self.width_rad
        f_l = np.array([math.exp(t) for t in (-x * x).ravel().tolist()]).reshape(angle.shape)
        v = rate / self.max_velocity_rad_s
        concentric = v >= 0
        f_v = np.empty_like(v)
        vc = v[concentric]
        f_v[concentric] = np.maximum(0.0, (1.0 - vc) / (1.0 + vc / self.curvature))
        ve = v[~concentric]
        tanh = np.array([math.tanh(t) for t in (5.0 * ve).tolist()])
        f_v[~concentric] = np.minimum(self.eccentric_max, 1.0 - (self.eccentric_max - 1.0) * tanh)
        return np.asarray(f_l * f_v, dtype=np.float64)


@dataclass(frozen=True)
class PassiveJoint:
    """Passive joint torque :math:`F_s(\\vartheta, \\dot\\vartheta)` of eq. (5), Nm.

    .. math::

        F_s = -k (\\vartheta - \\vartheta_0) - b \\dot\\vartheta
              + k_e \\left(e^{-(\\vartheta - \\vartheta_{lo}) / s}
              - e^{-(\\vartheta_{hi} - \\vartheta) / s}\\right)

    a linear tone around a rest angle plus exponential end-of-range stiffness.
    """

    stiffness_nm_per_rad: float = 0.3
    rest_angle_rad: float = 2.1
    damping_nm_s_per_rad: float = 0.1
    range_rad: tuple[float, float] = (0.0, 2.27)
    end_stiffness_nm: float = 0.5
    end_scale_rad: float = 0.1

    def __post_init__(self) -> None:
        if not (self.stiffness_nm_per_rad >= 0 and self.damping_nm_s_per_rad >= 0):
            raise ValueError("passive stiffness and damping must be >= 0")
        if not self.end_scale_rad > 0:
            raise ValueError("end_scale_rad must be > 0")

    def __call__(self, angle_rad: float, velocity_rad_s: float) -> float:
        lo, hi = self.range_rad
        s = self.end_scale_rad
        ends = self.end_stiffness_nm * (
            math.exp(min(50.0, -(angle_rad - lo) / s)) - math.exp(min(50.0, -(hi - angle_rad) / s))
        )
        lin = -self.stiffness_nm_per_rad * (angle_rad - self.rest_angle_rad)
        return float(lin - self.damping_nm_s_per_rad * velocity_rad_s + ends)


class FatigueModel:
    """Muscle fitness under stimulation, Riener & Veltink (1998).

    .. math::

        \\dot\\mu = \\frac{(\\mu_{min} - \\mu)\\, a}{T_{fat}}
                  + \\frac{(1 - \\mu)(1 - a)}{T_{rec}}

    with activation ``a`` in [0, 1]; the active torque is multiplied by ``mu``.
    Integrated exactly for constant ``a`` over a step (a linear ODE).

    Parameters
    ----------
    mu_min : float
        Fitness reached under sustained full activation (0.2).
    fatigue_time_s, recovery_time_s : float
        ``T_fat`` (30 s) and ``T_rec`` (50 s).
    """

    def __init__(
        self, mu_min: float = 0.2, fatigue_time_s: float = 30.0, recovery_time_s: float = 50.0
    ) -> None:
        if not 0 <= mu_min < 1:
            raise ValueError(f"mu_min must lie in [0, 1), got {mu_min!r}")
        if not (fatigue_time_s > 0 and recovery_time_s > 0):
            raise ValueError("fatigue_time_s and recovery_time_s must be > 0")
        self.mu_min = float(mu_min)
        self.fatigue_time_s = float(fatigue_time_s)
        self.recovery_time_s = float(recovery_time_s)
        self.fitness = 1.0

    def step(self, activation: float, dt: float) -> float:
        """Advance ``dt`` seconds at ``activation``; return the new fitness."""
        a = min(1.0, max(0.0, float(activation)))
        rate = a / self.fatigue_time_s + (1.0 - a) / self.recovery_time_s
        target = (self.mu_min * a / self.fatigue_time_s + (1.0 - a) / self.recovery_time_s) / rate
        self.fitness = target + (self.fitness - target) * math.exp(-rate * dt)
        return self.fitness

    def rest(self, seconds: float) -> float:
        """Recover for ``seconds`` without stimulation."""
        if not seconds >= 0:
            raise ValueError(f"seconds must be >= 0, got {seconds!r}")
        return self.step(0.0, seconds) if seconds > 0 else self.fitness


class SpasticReflex:
    """Velocity-dependent stretch reflex of a spastic antagonist (Feng & Mak 2002).

    .. math::

        \\tau(t) = -g \\max(0, v_{stretch}(t - T_r) - v_{th})

    opposing the stretch, with stretch velocity ``v_stretch`` (rad/s) delayed by
    the reflex latency ``T_r`` (~100 ms). Spastic muscle: lowered threshold,
    raised gain; ``gain = 0`` is no spasticity.
    """

    def __init__(
        self, gain_nm_s_per_rad: float = 0.0, threshold_rad_s: float = 0.2, delay_s: float = 0.1
    ) -> None:
        if not (gain_nm_s_per_rad >= 0 and threshold_rad_s >= 0 and delay_s >= 0):
            raise ValueError("reflex gain, threshold and delay must be >= 0")
        self.gain = float(gain_nm_s_per_rad)
        self.threshold = float(threshold_rad_s)
        self.delay_s = float(delay_s)
        self._history: deque[float] = deque()

    def reset(self) -> None:
        self._history.clear()

    def step(self, stretch_velocity_rad_s: float, dt: float) -> float:
        """Record the stretch velocity now; return the reflex torque (<= 0 opposes it), Nm.

        Called once per control period ``dt``; the latency is rounded to periods.
        """
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        lag = round(self.delay_s / dt)
        self._history.append(float(stretch_velocity_rad_s))
        v = self._history[0] if len(self._history) > lag else 0.0
        while len(self._history) > lag:
            v = self._history.popleft()
        return -self.gain * max(0.0, v - self.threshold)


#: impulse responses of the LAD by (natural frequency, delay, dt, n): pure functions of
#: those, asked for on every evaluation of an identification fit
_IMPULSE_RESPONSES: dict[tuple[float, float, float, int], FloatArray] = {}


class HammersteinMuscle:
    """IRC -> transport delay -> critically damped second-order LAD -> torque.

    The IRC is a cubic smoothstep between a threshold and a saturation pulse
    width,

    .. math::

        w(u) = x^2 (3 - 2x), \\quad
        x = \\operatorname{clip}\\left(\\frac{u - u_{th}}{u_{sat} - u_{th}}, 0, 1\\right),

    which is smooth at both ends and has the closed-form inverse
    :math:`x = 1/2 - \\sin(\\arcsin(1 - 2w)/3)`. With ``recruitment_shape="logistic"``
    the IRC is instead a logistic of steepness :math:`k` normalised to 0 at the
    threshold and 1 at saturation,
    :math:`w = (L(x) - L(0)) / (L(1) - L(0))`, :math:`L(x) = 1 / (1 + e^{-k (x - 1/2)})`:
    the form of the virtual patients' true muscles (:mod:`sim.population`),
    which the identification (a smoothstep fit) never matches exactly. The LAD is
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
    force_length_velocity : ForceLengthVelocity, optional
        :math:`F_m` of eq. (5), applied when :meth:`step` gets the joint state.
    fatigue : FatigueModel, optional
        Fitness that falls under stimulation and recovers in rest.
    recruitment_shape : {"smoothstep", "logistic"}
        Form of the IRC (the controllers' models are smoothstep).
    steepness : float
        Logistic steepness :math:`k` (``recruitment_shape="logistic"`` only).
    """

    def __init__(
        self,
        peak_torque_nm: float,
        *,
        threshold_us: float = 40.0,
        saturation_us: float = 250.0,
        natural_frequency_rad_s: float = DEFAULT_NATURAL_FREQUENCY_RAD_S,
        delay_s: float = 0.02,
        force_length_velocity: ForceLengthVelocity | None = None,
        fatigue: FatigueModel | None = None,
        recruitment_shape: str = "smoothstep",
        steepness: float = 8.0,
    ) -> None:
        if recruitment_shape not in RECRUITMENT_SHAPES:
            raise ValueError(f"recruitment_shape must be one of {RECRUITMENT_SHAPES}")
        if not steepness > 0:
            raise ValueError(f"steepness must be > 0, got {steepness!r}")
        self.recruitment_shape = recruitment_shape
        self.steepness = float(steepness)
        k = self.steepness
        self._l0 = 1.0 / (1.0 + math.exp(0.5 * k))
        self._l1 = 1.0 / (1.0 + math.exp(-0.5 * k))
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
        self.force_length_velocity = force_length_velocity
        self.fatigue = fatigue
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

    def _recruitment_scalar(self, u: float) -> float:
        x = (u - self.threshold_us) / (self.saturation_us - self.threshold_us)
        x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
        if self.recruitment_shape == "logistic":
            lx = 1.0 / (1.0 + math.exp(-self.steepness * (x - 0.5)))
            return (lx - self._l0) / (self._l1 - self._l0)
        return x * x * (3.0 - 2.0 * x)

    def recruitment(self, pulse_width_us: npt.ArrayLike) -> FloatArray:
        """IRC: pulse width (us) -> normalised activation in [0, 1]."""
        u = np.asarray(pulse_width_us, dtype=np.float64)
        x = np.clip((u - self.threshold_us) / (self.saturation_us - self.threshold_us), 0.0, 1.0)
        if self.recruitment_shape == "logistic":
            lx = 1.0 / (1.0 + np.exp(-self.steepness * (x - 0.5)))
            return np.asarray((lx - self._l0) / (self._l1 - self._l0), dtype=np.float64)
        return np.asarray(x * x * (3.0 - 2.0 * x), dtype=np.float64)

    def inverse_recruitment(self, activation: npt.ArrayLike) -> FloatArray:
        """Inverse IRC: activation -> the smallest pulse width (us) that gives it.

        Activation <= 0 maps to 0 us (no stimulation), >= 1 to the saturation
        pulse width.
        """
        w = np.clip(np.asarray(activation, dtype=np.float64), 0.0, 1.0)
        if self.recruitment_shape == "logistic":
            lx = np.clip(self._l0 + w * (self._l1 - self._l0), 1e-300, 1.0 - 1e-16)
            x = np.clip(0.5 - np.log(1.0 / lx - 1.0) / self.steepness, 0.0, 1.0)
        else:
            x = 0.5 - np.sin(np.arcsin(1.0 - 2.0 * w) / 3.0)
        pw = self.threshold_us + x * (self.saturation_us - self.threshold_us)
        return np.asarray(np.where(w > 0.0, pw, 0.0), dtype=np.float64)

    def inverse_recruitment_scalar(self, activation: float) -> float:
        """:meth:`inverse_recruitment` of one activation: the same number, no arrays.

        The same numpy ufuncs (``sin``, ``arcsin``: numpy's own, not ``math``'s) on a
        scalar, so the result is bit for bit the array version's.
        """
        w = float(activation)
        w = 0.0 if w < 0.0 else (1.0 if w > 1.0 else w)  # NaN stays NaN: 0 us below
        if not w > 0.0:
            return 0.0
        x = 0.5 - float(np.sin(np.arcsin(1.0 - 2.0 * w) / 3.0))
        return self.threshold_us + x * (self.saturation_us - self.threshold_us)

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

    def params(self) -> dict[str, float]:
        """The Hammerstein parameters (IRC and LAD) as a JSON-able dict."""
        return {
            "peak_torque_nm": self.peak_torque_nm,
            "threshold_us": self.threshold_us,
            "saturation_us": self.saturation_us,
            "natural_frequency_rad_s": self.natural_frequency_rad_s,
            "delay_s": self.delay_s,
        }

    @classmethod
    def from_params(cls, params: dict[str, float]) -> HammersteinMuscle:
        """Inverse of :meth:`params` (extra keys are ignored)."""
        return cls(
            float(params["peak_torque_nm"]),
            threshold_us=float(params["threshold_us"]),
            saturation_us=float(params["saturation_us"]),
            natural_frequency_rad_s=float(params["natural_frequency_rad_s"]),
            delay_s=float(params["delay_s"]),
        )

    def torque_curve(self, pulse_width_us: npt.ArrayLike) -> FloatArray:
        """Steady isometric torque :math:`T_{peak} h_{IRC}(u)`, Nm (the IRC in torque units)."""
        return np.asarray(self.peak_torque_nm * self.recruitment(pulse_width_us))

    def rest(self, seconds: float) -> None:
        """No stimulation for ``seconds``: activation decays, fitness recovers."""
        if not seconds >= 0:
            raise ValueError(f"seconds must be >= 0, got {seconds!r}")
        self.reset()
        if self.fatigue is not None:
            self.fatigue.rest(seconds)

    def impulse_response(self, dt: float, n: int) -> FloatArray:
        """Per-period mean activation after a unit activation held for the first period.

        The LAD with delay under zero-order hold is linear in the per-period
        activation ``w_k``, so the isometric torque of eq. (5) at a fixed angle is
        :math:`y = T_{peak}\\, (h * w)`; :meth:`isometric_response` uses this.
        """
        key = (float(self.natural_frequency_rad_s), float(self.delay_s), float(dt), int(n))
        cached = _IMPULSE_RESPONSES.get(key)
        if cached is None:
            probe = HammersteinMuscle(
                1.0,
                threshold_us=0.0,
                saturation_us=MAX_PULSE_WIDTH_US,
                natural_frequency_rad_s=self.natural_frequency_rad_s,
                delay_s=self.delay_s,
            )
            cached = np.zeros(n)
            for k in range(n):
                cached[k] = probe._step_activation(1.0 if k == 0 else 0.0, dt, clip=False)
            cached.flags.writeable = False
            if len(_IMPULSE_RESPONSES) >= 256:  # bounded: drop the oldest
                _IMPULSE_RESPONSES.pop(next(iter(_IMPULSE_RESPONSES)))
            _IMPULSE_RESPONSES[key] = cached
        return cached.copy()

    def isometric_response(self, pulse_width_us: npt.ArrayLike, dt: float) -> FloatArray:
        """Isometric torque (Nm) for a pulse-width sequence, one value per period, no fatigue.

        The Hammerstein model of Fig. 5: IRC, then the LAD with delay (exact
        for piecewise-constant stimulation), times the peak torque.
        """
        u = np.asarray(pulse_width_us, dtype=np.float64)
        h = self.impulse_response(
            dt, min(u.shape[0], max(8, int(25.0 / (self.natural_frequency_rad_s * dt))))
        )
        w = self.recruitment(u)
        y = np.convolve(w, h)[: u.shape[0]]
        return np.asarray(self.peak_torque_nm * np.clip(y, 0.0, 1.0), dtype=np.float64)

    def _step_activation(self, w: float, dt: float, *, clip: bool = True) -> float:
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
        mean_activation = float((self._x[2] - z0) / dt)
        if not clip:
            return mean_activation
        return 0.0 if mean_activation < 0.0 else (1.0 if mean_activation > 1.0 else mean_activation)

    def step(
        self,
        pulse_width_us: float,
        dt: float,
        angle_rad: float | None = None,
        shortening_velocity_rad_s: float = 0.0,
    ) -> float:
        """Apply ``pulse_width_us`` for ``dt`` seconds; return the mean active torque, Nm.

        Eq. (5) without the passive term: :math:`h(u, t)\\, F_m(\\vartheta,
        \\dot\\vartheta)\\, \\mu`, with :math:`F_m = 1` unless ``angle_rad`` is
        given and the muscle has a :class:`ForceLengthVelocity`, and the fitness
        :math:`\\mu = 1` without a :class:`FatigueModel`.

        Parameters
        ----------
        pulse_width_us : float
            Stimulation pulse width for this period (negative or NaN is treated
            as 0; the safety supervisor is what limits it).
        dt : float
            Period length, s.
        angle_rad, shortening_velocity_rad_s : float, optional
            Joint angle and the muscle's shortening velocity, for :math:`F_m`.
        """
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        pw = float(pulse_width_us) if pulse_width_us > 0 else 0.0
        w = self._recruitment_scalar(pw)
        a = self._step_activation(w, dt)
        factor = 1.0
        if angle_rad is not None and self.force_length_velocity is not None:
            factor = self.force_length_velocity(angle_rad, shortening_velocity_rad_s)
        if self.fatigue is not None:
            factor *= self.fatigue.fitness
            self.fatigue.step(a, dt)
        return self.peak_torque_nm * a * factor
