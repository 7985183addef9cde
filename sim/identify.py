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

The 3-D arm (station ``exo3d_fes``): :func:`record_arm` holds the relaxed arm at
:data:`ARM_HOLD_POSES` and moves it along :func:`arm_excitation`, recording the
robot's torques; :func:`fit_arm` fits the gravity first moments and the elbow tone to
the holds and the segment masses to the excitation by linear least squares
(docs/MODELS.md, "Identification of the 3-D arm").

References
----------
F. Le, I. Markovsky, C. T. Freeman, E. Rogers (2010), "Identification of
electrically stimulated muscle models of stroke patients", Control Eng. Pract.
18(4), 396-407 ([S5] of paper 003).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.signal import butter, savgol_filter, sosfiltfilt

from sim.muscle import MAX_PULSE_WIDTH_US, HammersteinMuscle
from sim.patient import ArmAnthropometrics
from sim.plants.arm5 import ArmDynamics, build_arm5, joint_dof_indices, joint_qpos_indices

__all__ = [
    "ARM_HOLD_POSES",
    "EXCITATIONS",
    "ArmFit",
    "ArmRecording",
    "HammersteinFit",
    "IdentificationError",
    "IsometricRecording",
    "arm_excitation",
    "arm_inverse_dynamics",
    "excitation",
    "filtered_noise",
    "fit_arm",
    "fit_hammerstein",
    "identification_error",
    "prms",
    "record_arm",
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


# ---------------------------------------------------------------------------
# The arm's gravity, inertia and tone (exo3d_fes): static holds and a slow excitation
# ---------------------------------------------------------------------------

#: Poses of the static holds, rad, joints a..e: three shoulder elevations, three elbow
#: angles, two planes of elevation and an internally rotated humerus (within the ranges
#: of :data:`sim.plants.arm5.JOINT_RANGES`; a default).
ARM_HOLD_POSES: tuple[tuple[float, float, float, float, float], ...] = tuple(
    (a, b, c, 0.0, e)
    for a, c in ((0.0, 0.0), (0.6, 0.0), (0.3, 0.5))
    for b in (0.3, 0.9, 1.5)
    for e in (0.4, 1.1, 1.8)
)
#: Centre of the slow excitation, rad (a..e), and each joint's amplitude and the three
#: frequencies (Hz) of its sum of sines (defaults: peak speeds about 0.6 rad/s).
ARM_EXCITATION_CENTRE = (0.3, 0.9, 0.0, 0.0, 1.2)
ARM_EXCITATION_AMPLITUDE_RAD = (0.35, 0.45, 0.3, 0.0, 0.45)
ARM_EXCITATION_HZ = {
    0: (0.11, 0.23, 0.37),
    1: (0.13, 0.29, 0.41),
    2: (0.17, 0.31, 0.43),
    4: (0.19, 0.27, 0.47),
}
#: Savitzky-Golay window (samples) and order that differentiate the measured angles.
ARM_SAVGOL_WINDOW = 11
ARM_SAVGOL_ORDER = 3


def arm_excitation(duration_s: float, dt: float, seed: int = 0) -> FloatArray:
    """The slow excitation the robot moves the relaxed arm along: angles (N, 5), a..e.

    Each moved joint follows a sum of three sines (random phases) around
    :data:`ARM_EXCITATION_CENTRE`, tapered in and out over 2 s, so the arm starts
    and ends at rest at the centre pose.
    """
    if not duration_s > 4.0 or not dt > 0:
        raise ValueError("need duration_s > 4 and dt > 0")
    n = max(2, round(duration_s / dt))
    t = np.arange(n) * dt
    taper = np.clip(np.minimum(t, t[-1] - t) / 2.0, 0.0, 1.0)
    taper = np.sin(0.5 * math.pi * taper) ** 2
    rng = np.random.default_rng([int(seed), 71])
    q = np.tile(np.asarray(ARM_EXCITATION_CENTRE, dtype=np.float64), (n, 1))
    for j, freqs in ARM_EXCITATION_HZ.items():
        phases = rng.uniform(0.0, 2.0 * math.pi, len(freqs))
        wave = sum(np.sin(2.0 * math.pi * f * t + p) for f, p in zip(freqs, phases, strict=True))
        q[:, j] += ARM_EXCITATION_AMPLITUDE_RAD[j] * taper * np.asarray(wave) / len(freqs)
    return q


@dataclass(frozen=True)
class ArmRecording:
    """The arm test of one session: the holds and the excitation, angles and robot torques.

    ``hold_q`` / ``hold_torque_nm`` (P, 5): the measured angles and the torque the robot
    needed to hold each pose still; ``q`` / ``torque_nm`` (N, 5): the measured angles and
    the robot's torque along the slow excitation, one sample per ``dt``. Joints a..e.
    """

    hold_q: FloatArray
    hold_torque_nm: FloatArray
    q: FloatArray
    torque_nm: FloatArray
    dt: float

    def as_dict(self) -> dict[str, object]:
        return {
            "hold_q": self.hold_q.tolist(),
            "hold_torque_nm": self.hold_torque_nm.tolist(),
            "q": self.q.tolist(),
            "torque_nm": self.torque_nm.tolist(),
            "dt": self.dt,
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> ArmRecording:
        arrays = [
            np.asarray(data[k], dtype=np.float64) for k in ("hold_q", "hold_torque_nm", "q")
        ] + [np.asarray(data["torque_nm"], dtype=np.float64)]
        hq, ht, q, tq = arrays
        if hq.shape != ht.shape or q.shape != tq.shape or hq.ndim != 2 or q.ndim != 2:
            raise ValueError("an arm recording needs matching (P, 5) holds and (N, 5) series")
        if hq.shape[1] != 5 or q.shape[1] != 5:
            raise ValueError("an arm recording has the five joints a..e")
        return cls(hq, ht, q, tq, float(data["dt"]))  # type: ignore[arg-type]


@dataclass(frozen=True)
class ArmFit:
    """The arm identified from an :class:`ArmRecording` (the controllers' arm model).

    ``masses_kg``: upper arm, forearm, hand, in the controllers' model form (COMs and
    gyration at the tables' fractions of the measured lengths);
    ``first_moments_kgm``: the gravity parameters (see
    :meth:`sim.plants.arm5.ArmDynamics.first_moments`); the relaxed elbow tone
    ``tone_nm_per_rad (rest - e)``; the variance of the hold and excitation torques
    the model accounts for; ``gravity_identified`` is False when the springs carried
    (nearly) all the weight during the holds, so the first moments came from the
    excitation alone.
    """

    masses_kg: tuple[float, float, float]
    first_moments_kgm: tuple[float, float]
    tone_nm_per_rad: float
    tone_rest_rad: float
    hold_vaf_percent: float
    excitation_vaf_percent: float
    gravity_identified: bool

    def as_dict(self) -> dict[str, object]:
        return {
            "masses_kg": list(self.masses_kg),
            "first_moments_kgm": list(self.first_moments_kgm),
            "tone_nm_per_rad": self.tone_nm_per_rad,
            "tone_rest_rad": self.tone_rest_rad,
            "hold_vaf_percent": self.hold_vaf_percent,
            "excitation_vaf_percent": self.excitation_vaf_percent,
            "gravity_identified": self.gravity_identified,
        }


def arm_inverse_dynamics(
    model: mujoco.MjModel, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike
) -> FloatArray:
    """Joint torques (N, 5), a..e, that move ``model`` along ``q, qd, qdd`` (MuJoCo inverse).

    The generalized force beyond the model's passive forces (springs, damping and the
    exoskeleton's gravity support): what the robot and the patient must supply.
    """
    qs = np.atleast_2d(np.asarray(q, dtype=np.float64))
    vs = np.atleast_2d(np.asarray(qd, dtype=np.float64))
    accs = np.atleast_2d(np.asarray(qdd, dtype=np.float64))
    qidx, didx = joint_qpos_indices(model), joint_dof_indices(model)
    data = mujoco.MjData(model)
    out = np.zeros((qs.shape[0], 5))
    for i in range(qs.shape[0]):
        data.qpos[qidx] = qs[i]
        data.qvel[didx] = vs[i]
        data.qacc[didx] = accs[i]
        mujoco.mj_inverse(model, data)
        out[i] = data.qfrc_inverse[didx]
    return out


def _arm_regressor(
    models: list[mujoco.MjModel],
    masses0: FloatArray,
    delta: float,
    q: FloatArray,
    qd: FloatArray,
    qdd: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """``tau = tau0 + Y m`` (exact: the torques are linear in the segment masses)."""
    base = arm_inverse_dynamics(models[0], q, qd, qdd)
    cols = [(arm_inverse_dynamics(m, q, qd, qdd) - base) / delta for m in models[1:]]
    y = np.stack(cols, axis=-1)  # (N, 5, 3)
    tau0 = base - y @ masses0
    return tau0, y


def fit_arm(
    recording: ArmRecording,
    arm: ArmAnthropometrics,
    support_fraction: float,
    deltoid_axis_tilt: tuple[float, float] = (0.0, 0.0),
) -> ArmFit:
    """Least squares on the arm test: gravity from the holds, inertia from the excitation.

    The controllers' arm has the tables' form (:meth:`ArmDynamics.unit_form` of the
    measured lengths) with three unknown segment masses; every joint torque is
    linear in them, so the regressor ``Y`` comes exactly from MuJoCo's inverse dynamics
    of that form with each mass in turn changed. The gravity torque depends on the
    masses through two first moments ``h = C m`` only.

    1. Holds (zero velocity): ``tau = tau0(q) + Y_h(q) h - [0, 0, 0, 0, c - k e]``,
       linear least squares for ``h`` and the relaxed elbow tone ``k (rest - e)``
       (``c = k rest``).
    2. Excitation: the angles differentiated (Savitzky-Golay), the tone of step 1
       removed, ``tau - tau0 = Y m`` solved for ``m`` under ``C m = h`` (only the
       combination of masses gravity does not see comes from the accelerations);
       without gravity in the holds (springs at 100 %) ``m`` is fitted freely.

    Returns
    -------
    ArmFit
        The masses may come out non-positive for a bad recording: the caller decides
        (the station then keeps the tables and raises an ``identification_failure``).
    """
    form = ArmDynamics.unit_form(arm)  # lengths only: the fit never sees the body mass
    masses0 = np.asarray(form.masses, dtype=np.float64)
    delta = 0.5
    models = [build_arm5(arm, support_fraction, deltoid_axis_tilt=deltoid_axis_tilt, dynamics=form)]
    for k in range(3):
        bumped = masses0.copy()
        bumped[k] += delta
        models.append(
            build_arm5(
                arm,
                support_fraction,
                deltoid_axis_tilt=deltoid_axis_tilt,
                dynamics=form.with_masses(bumped.tolist()),
            )
        )
    u, f, h = form.segments()
    lu = arm.upper_arm_length_m
    c = np.array(
        [
            [u.com_m, lu, lu],
            [0.0, f.com_m, arm.forearm_length_m + arm.hand_centre_m + h.com_m],
        ]
    )
    c_pinv = c.T @ np.linalg.inv(c @ c.T)

    # 1. holds
    hq = recording.hold_q
    zeros = np.zeros_like(hq)
    tau0_h, y_h = _arm_regressor(models, masses0, delta, hq, zeros, zeros)
    y_grav = y_h @ c_pinv  # (P, 5, 2): gravity columns per first moment
    p = hq.shape[0]
    tone_cols = np.zeros((p, 5, 2))
    tone_cols[:, 4, 0] = -1.0  # - c
    tone_cols[:, 4, 1] = hq[:, 4]  # + k e
    gravity_seen = float(np.max(np.abs(y_grav))) > 1e-3
    cols = np.concatenate([y_grav, tone_cols], axis=-1) if gravity_seen else tone_cols
    target_h = (recording.hold_torque_nm - tau0_h).reshape(-1)
    theta, *_ = np.linalg.lstsq(cols.reshape(-1, cols.shape[-1]), target_h, rcond=None)
    c_tone, k_tone = float(theta[-2]), float(theta[-1])
    hold_fit = cols.reshape(-1, cols.shape[-1]) @ theta
    hold_vaf = vaf_percent(target_h, hold_fit)

    # 2. excitation
    dt = recording.dt
    window = min(ARM_SAVGOL_WINDOW, recording.q.shape[0] - (1 - recording.q.shape[0] % 2))
    qf = savgol_filter(recording.q, window, ARM_SAVGOL_ORDER, axis=0)
    qd = savgol_filter(recording.q, window, ARM_SAVGOL_ORDER, deriv=1, delta=dt, axis=0)
    qdd = savgol_filter(recording.q, window, ARM_SAVGOL_ORDER, deriv=2, delta=dt, axis=0)
    keep = slice(window, recording.q.shape[0] - window)
    qf, qd, qdd = qf[keep], qd[keep], qdd[keep]
    tau0_d, y_d = _arm_regressor(models, masses0, delta, qf, qd, qdd)
    target_d = recording.torque_nm[keep] - tau0_d
    target_d[:, 4] += c_tone - k_tone * qf[:, 4]
    yd = y_d.reshape(-1, 3)
    td = target_d.reshape(-1)
    if gravity_seen:
        moments = np.asarray(theta[:2], dtype=np.float64)
        m_p = c_pinv @ moments
        null = np.linalg.svd(c)[2][-1]  # the mass direction gravity does not see
        z, *_ = np.linalg.lstsq((yd @ null)[:, None], td - yd @ m_p, rcond=None)
        masses = m_p + null * float(z[0])
    else:
        masses, *_ = np.linalg.lstsq(yd, td, rcond=None)
    exc_vaf = vaf_percent(td, yd @ masses)
    moments_fit = c @ masses
    tone = max(0.0, k_tone)
    rest = c_tone / k_tone if k_tone > 1e-3 else 0.0
    return ArmFit(
        masses_kg=(float(masses[0]), float(masses[1]), float(masses[2])),
        first_moments_kgm=(float(moments_fit[0]), float(moments_fit[1])),
        tone_nm_per_rad=tone,
        tone_rest_rad=float(rest),
        hold_vaf_percent=hold_vaf,
        excitation_vaf_percent=exc_vaf,
        gravity_identified=gravity_seen,
    )


def record_arm(
    model: mujoco.MjModel,
    excitation_q: npt.ArrayLike,
    dt: float,
    *,
    patient_torque: Callable[[FloatArray, FloatArray, float], FloatArray],
    angle_noise_rad: float,
    torque_noise_nm: float,
    rng: np.random.Generator,
    hold_poses: npt.ArrayLike = ARM_HOLD_POSES,
) -> ArmRecording:
    """Run the arm test on a (true) arm: the robot holds each pose, then moves the excitation.

    The robot's torque is the inverse dynamics of ``model`` (its springs and passive
    joints included) less what the relaxed patient adds, ``patient_torque(q, qd, dt)``
    (tone, stretch reflexes; called once per sample in time order, holds first, with
    zero rate), with sensor noise on the torques and the angles.
    """
    poses = np.asarray(hold_poses, dtype=np.float64)
    q = np.asarray(excitation_q, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 5 or q.ndim != 2 or q.shape[1] != 5:
        raise ValueError("hold poses and excitation must be (P, 5) and (N, 5)")
    zeros = np.zeros_like(poses)
    hold = arm_inverse_dynamics(model, poses, zeros, zeros)
    hold -= np.array([patient_torque(p, np.zeros(5), dt) for p in poses])
    qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    tau = arm_inverse_dynamics(model, q, qd, qdd)
    tau -= np.array([patient_torque(q[i], qd[i], dt) for i in range(q.shape[0])])
    return ArmRecording(
        hold_q=poses + angle_noise_rad * rng.standard_normal(poses.shape),
        hold_torque_nm=hold + torque_noise_nm * rng.standard_normal(hold.shape),
        q=q + angle_noise_rad * rng.standard_normal(q.shape),
        torque_nm=tau + torque_noise_nm * rng.standard_normal(tau.shape),
        dt=float(dt),
    )
