"""Excitation signals and Hammerstein identification of a stimulated muscle (paper 003).

Isometric test (paper 003, "Modeling Human Muscle Response to FES Stimulation"):
the robot is locked with the elbow near pi/2, a pulse-width sequence is applied
and the elbow torque recorded. The four candidate inputs of Fig. S1 are
:func:`triangular_ramp`, :func:`filtered_noise`, :func:`staircase` (recommended:
mixed step widths tau, 2 tau, 3 tau for a third of the test each, tau = E_s / 4
with E_s the 98 % settling time, widths randomized) and :func:`prms` (a
pseudo-random multilevel sequence). :func:`fit_hammerstein` fits the IRC
(threshold, saturation, peak torque) and the LAD (natural frequency, delay) of
:class:`sim.muscle.HammersteinMuscle` by nonlinear least squares and reports the
variance accounted for (VAF).

References
----------
F. Le, I. Markovsky, C. T. Freeman, E. Rogers (2010), "Identification of
electrically stimulated muscle models of stroke patients", Control Eng. Pract.
18(4), 396-407 ([S5] of paper 003).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.signal import butter, sosfiltfilt

from sim.muscle import MAX_PULSE_WIDTH_US, HammersteinMuscle

__all__ = [
    "EXCITATIONS",
    "HammersteinFit",
    "IdentificationError",
    "IsometricRecording",
    "excitation",
    "filtered_noise",
    "fit_hammerstein",
    "identification_error",
    "prms",
    "record_isometric",
    "settling_time_s",
    "staircase",
    "triangular_ramp",
    "vaf_percent",
]

FloatArray = npt.NDArray[np.float64]

EXCITATIONS = ("staircase", "triangular_ramp", "filtered_noise", "prms")


def _check(duration_s: float, dt: float, max_us: float) -> int:
    if not duration_s > 0 or not dt > 0:
        raise ValueError("duration_s and dt must be > 0")
    if not 0 < max_us <= MAX_PULSE_WIDTH_US:
        raise ValueError(f"max_us must lie in (0, {MAX_PULSE_WIDTH_US}]")
    return max(2, round(duration_s / dt))


def settling_time_s(natural_frequency_rad_s: float) -> float:
    """98 % settling time of the critically damped LAD ``wn^2/(s+wn)^2``, s (5.834 / wn)."""
    if not natural_frequency_rad_s > 0:
        raise ValueError("natural_frequency_rad_s must be > 0")
    return 5.8335 / natural_frequency_rad_s


def triangular_ramp(duration_s: float, dt: float, max_us: float = 300.0) -> FloatArray:
    """Fig. S1(a): pulse width rising linearly from 0 to ``max_us`` and back to 0."""
    n = _check(duration_s, dt, max_us)
    x = np.linspace(0.0, 2.0, n)
    return np.asarray(max_us * (1.0 - np.abs(1.0 - x)), dtype=np.float64)


def filtered_noise(
    duration_s: float, dt: float, max_us: float = 300.0, cutoff_hz: float = 0.3, seed: int = 0
) -> FloatArray:
    """Fig. S1(b): low-pass filtered white noise, offset and scaled to span 0..``max_us``."""
    n = _check(duration_s, dt, max_us)
    if not 0 < cutoff_hz < 0.5 / dt:
        raise ValueError("cutoff_hz must lie below the Nyquist frequency")
    rng = np.random.default_rng(seed)
    sos = butter(2, cutoff_hz, fs=1.0 / dt, output="sos")
    x = sosfiltfilt(sos, rng.standard_normal(n))
    x = (x - x.min()) / max(float(np.ptp(x)), 1e-12)
    return np.asarray(max_us * x, dtype=np.float64)


def staircase(
    duration_s: float, dt: float, tau_s: float, max_us: float = 300.0, seed: int = 0
) -> FloatArray:
    """Fig. S1(c): random levels held for tau, 2 tau and 3 tau, a third of the test each.

    The widths are shuffled within each third (randomized, as recommended) and
    the levels drawn uniformly over ``[0, max_us]``.
    """
    n = _check(duration_s, dt, max_us)
    if not tau_s >= dt:
        raise ValueError(f"tau_s must be >= dt, got {tau_s!r}")
    rng = np.random.default_rng(seed)
    widths: list[int] = []
    third = n / 3.0
    for mult in (1, 2, 3):
        w = max(1, round(mult * tau_s / dt))
        count = max(1, round(third / w))
        widths.extend([w] * count)
    order = rng.permutation(len(widths))
    out = np.zeros(n)
    i = 0
    for k in order:
        if i >= n:
            break
        out[i : i + widths[k]] = rng.uniform(0.0, max_us)
        i += widths[k]
    if i < n:
        out[i:] = rng.uniform(0.0, max_us)
    return out


def prms(
    duration_s: float,
    dt: float,
    hold_s: float,
    levels: int = 8,
    max_us: float = 300.0,
    seed: int = 0,
) -> FloatArray:
    """Fig. S1(d): pseudo-random multilevel sequence, levels uniform over 0..``max_us``.

    A maximal-length shift-register sequence (period 2^7 - 1) selects among
    ``levels`` equally spaced levels for each hold interval, so the signal is
    periodic, deterministic and white-like in its autocorrelation.
    """
    n = _check(duration_s, dt, max_us)
    if not levels >= 2 or not hold_s >= dt:
        raise ValueError("need levels >= 2 and hold_s >= dt")
    rng = np.random.default_rng(seed)
    state = [int(b) for b in rng.integers(0, 2, 7)]
    if not any(state):
        state[0] = 1
    bits_per_level = max(1, math.ceil(math.log2(levels)))
    hold = max(1, round(hold_s / dt))
    out = np.zeros(n)
    for start in range(0, n, hold):
        value = 0
        for _ in range(bits_per_level):
            new = state[6] ^ state[5]  # x^7 + x^6 + 1
            state = [new, *state[:6]]
            value = (value << 1) | new
        out[start : start + hold] = max_us * (value % levels) / (levels - 1)
    return out


def excitation(kind: str, duration_s: float, dt: float, tau_s: float, seed: int = 0) -> FloatArray:
    """One of :data:`EXCITATIONS` with sensible defaults (``tau_s`` sets the time scale)."""
    if kind == "staircase":
        return staircase(duration_s, dt, tau_s, seed=seed)
    if kind == "triangular_ramp":
        return triangular_ramp(duration_s, dt)
    if kind == "filtered_noise":
        return filtered_noise(
            duration_s, dt, cutoff_hz=min(0.5 / dt * 0.9, 0.25 / tau_s), seed=seed
        )
    if kind == "prms":
        return prms(duration_s, dt, hold_s=tau_s, seed=seed)
    raise ValueError(f"unknown excitation {kind!r}; known: {', '.join(EXCITATIONS)}")


def vaf_percent(measured: npt.ArrayLike, predicted: npt.ArrayLike) -> float:
    """Variance accounted for, :math:`100 (1 - \\mathrm{var}(y - \\hat y) / \\mathrm{var}(y))`."""
    y = np.asarray(measured, dtype=np.float64)
    yh = np.asarray(predicted, dtype=np.float64)
    var = float(np.var(y))
    if not var > 0:
        return 0.0
    return float(100.0 * (1.0 - np.var(y - yh) / var))


@dataclass(frozen=True)
class HammersteinFit:
    """A fitted Hammerstein muscle model and its quality."""

    params: dict[str, float]  # HammersteinMuscle.params()
    vaf_percent: float
    excitation: str
    n_samples: int

    def muscle(self) -> HammersteinMuscle:
        return HammersteinMuscle.from_params(self.params)

    def as_dict(self) -> dict[str, object]:
        """JSON-able: parameters, VAF, excitation and sample count."""
        return {
            "params": dict(self.params),
            "vaf_percent": self.vaf_percent,
            "excitation": self.excitation,
            "n_samples": self.n_samples,
        }


def _predict(theta: FloatArray, u: FloatArray, dt: float) -> FloatArray:
    peak, thr, span, wn, delay = theta
    muscle = HammersteinMuscle(
        float(peak),
        threshold_us=float(thr),
        saturation_us=float(min(MAX_PULSE_WIDTH_US, thr + span)),
        natural_frequency_rad_s=float(wn),
        delay_s=float(delay),
    )
    return muscle.isometric_response(u, dt)


def fit_hammerstein(
    pulse_width_us: npt.ArrayLike,
    torque_nm: npt.ArrayLike,
    dt: float,
    *,
    excitation_kind: str = "staircase",
) -> HammersteinFit:
    """Fit IRC and LAD of :class:`~sim.muscle.HammersteinMuscle` to an isometric test.

    Minimizes :math:`\\sum_t (y(t) - T_{peak} (h_{LAD} * h_{IRC}(u))(t))^2` over the
    peak torque, IRC threshold and saturation, LAD natural frequency and delay
    (bounded to physiological ranges), from a few starting points.

    Parameters
    ----------
    pulse_width_us, torque_nm : array_like
        The applied stimulation and the measured isometric torque, one sample per
        period ``dt``.
    dt : float
        Sample period, s.

    Returns
    -------
    HammersteinFit
        Parameters and the VAF of the fit, %.
    """
    u = np.asarray(pulse_width_us, dtype=np.float64)
    y = np.asarray(torque_nm, dtype=np.float64)
    if u.shape != y.shape or u.ndim != 1 or u.shape[0] < 20:
        raise ValueError("need equal-length 1-D pulse width and torque of >= 20 samples")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError("pulse width and torque must be finite")
    if not dt > 0:
        raise ValueError("dt must be > 0")
    lo = np.array([0.05, 0.0, 20.0, 0.5, 0.0])
    hi = np.array([50.0, 200.0, 300.0, 40.0, 0.1])
    peak0 = max(float(np.percentile(y, 99)), 0.1)
    best = None
    for thr0, wn0 in ((30.0, 3.0), (60.0, 8.0), (20.0, 15.0)):
        x0 = np.clip(np.array([peak0 * 1.05, thr0, 200.0, wn0, 0.02]), lo + 1e-6, hi - 1e-6)
        sol = least_squares(
            lambda th: _predict(th, u, dt) - y,
            x0,
            bounds=(lo, hi),
            x_scale=[1.0, 30.0, 30.0, 3.0, 0.02],
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    peak, thr, span, wn, delay = (float(v) for v in best.x)
    params = {
        "peak_torque_nm": peak,
        "threshold_us": thr,
        "saturation_us": min(MAX_PULSE_WIDTH_US, thr + span),
        "natural_frequency_rad_s": wn,
        "delay_s": delay,
    }
    return HammersteinFit(
        params=params,
        vaf_percent=vaf_percent(y, _predict(best.x, u, dt)),
        excitation=excitation_kind,
        n_samples=int(u.shape[0]),
    )


@dataclass(frozen=True)
class IsometricRecording:
    """One muscle's isometric identification test: the applied pulse widths and the torque."""

    muscle: str
    pulse_width_us: FloatArray
    torque_nm: FloatArray
    dt: float
    angle_rad: float

    def as_dict(self) -> dict[str, object]:
        return {
            "muscle": self.muscle,
            "pulse_width_us": [float(x) for x in self.pulse_width_us],
            "torque_nm": [float(x) for x in self.torque_nm],
            "dt": self.dt,
            "angle_rad": self.angle_rad,
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> IsometricRecording:
        u = np.asarray(data["pulse_width_us"], dtype=np.float64)
        y = np.asarray(data["torque_nm"], dtype=np.float64)
        if u.shape != y.shape or u.ndim != 1:
            raise ValueError("an isometric recording needs equal-length 1-D series")
        return cls(
            str(data["muscle"]),
            u,
            y,
            float(data["dt"]),  # type: ignore[arg-type]
            float(data["angle_rad"]),  # type: ignore[arg-type]
        )


def record_isometric(
    muscle: HammersteinMuscle,
    name: str,
    pulse_width_us: npt.ArrayLike,
    dt: float,
    angle_rad: float,
    *,
    noise_nm: float,
    rng: np.random.Generator,
) -> IsometricRecording:
    """Run an isometric test on a (true) muscle held at ``angle_rad``: torque with sensor noise.

    The muscle is stepped as the plant steps it (its F_m at the locked angle,
    its fatigue), so the recording is what a torque sensor would measure.
    """
    u = np.asarray(pulse_width_us, dtype=np.float64)
    muscle.reset()
    y = np.array([muscle.step(float(p), dt, angle_rad, 0.0) for p in u])
    y = y + noise_nm * rng.standard_normal(y.shape[0])
    muscle.reset()
    return IsometricRecording(name, u, np.asarray(y, dtype=np.float64), float(dt), float(angle_rad))


@dataclass(frozen=True)
class IdentificationError:
    """How far an identified muscle is from the hidden true one (simulation only)."""

    #: RMS over 0..max pulse width of the steady torque curves' difference, % of true peak
    irc_error_percent: float
    #: relative error of the LAD natural frequency, %
    lad_error_percent: float
    #: identified minus true delay, ms
    delay_error_ms: float

    def as_dict(self) -> dict[str, float]:
        return {
            "irc_error_percent": self.irc_error_percent,
            "lad_error_percent": self.lad_error_percent,
            "delay_error_ms": self.delay_error_ms,
        }


def identification_error(
    truth: HammersteinMuscle,
    model: HammersteinMuscle,
    max_us: float = MAX_PULSE_WIDTH_US,
    *,
    truth_scale: float = 1.0,
) -> IdentificationError:
    """Compare an identified model with the true muscle (IRC in torque, LAD, delay).

    ``truth_scale`` multiplies the true torque curve (its F_m at the test angle
    when the model's peak is the torque measured there).
    """
    grid = np.linspace(0.0, float(max_us), 121)
    diff = truth_scale * truth.torque_curve(grid) - model.torque_curve(grid)
    irc = 100.0 * float(np.sqrt(np.mean(diff**2))) / (truth_scale * truth.peak_torque_nm)
    lad = 100.0 * abs(model.natural_frequency_rad_s / truth.natural_frequency_rad_s - 1.0)
    return IdentificationError(irc, lad, 1000.0 * (model.delay_s - truth.delay_s))
