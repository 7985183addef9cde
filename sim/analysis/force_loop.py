"""The one-joint force loop of paper 001 (Fig. 4, eq. 9) and its describing function.

One decoupled robot joint ``G = 1 / (h11 s^2 + b_f s)`` (eq. 9; Coulomb friction
neglected as in the paper) is driven by the force controller through a motor
constant ``K_M``; the contact with the subject is a stiffness ``K_E``, so the
measured force is ``F = K_E theta``. The controller, a PI (``K_P = 0.6``,
``K_I = 0.06``) with or without the fuzzy PI tuner of eq. (8), runs at 50 Hz
with a zero-order hold; the joint is integrated exactly between samples.
Gaussian torque disturbance excites the loop as in Fig. 8.

The describing function of the fuzzy PI (eqs. 10-13, after Aracil and Gordillo)
is evaluated against ``-1/G`` for several contact stiffnesses: the data of Fig. 9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

from sim.control.fuzzy import FuzzyPITuner

__all__ = [
    "ForceLoopParams",
    "StepResponse",
    "describing_function",
    "saturation_df",
    "step_metrics",
    "step_response",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ForceLoopParams:
    """Parameters of the one-joint model (*defaults* from :mod:`sim.plants.five_bar`).

    Parameters
    ----------
    h11 : float
        Joint 1 inertia with the reflected rotor inertia, kg m^2.
    b_f : float
        Viscous friction, Nm s/rad (eq. 4).
    k_m : float
        Motor constant: joint torque per unit controller output.
    k_e : float
        Contact stiffness, N/rad (Fig. 5 uses 1).
    kp, ki : float
        PI gains (paper 001: 0.6 and 0.06; ``ki`` per second).
    period_s : float
        Control period (50 Hz).
    """

    h11: float = 0.465
    b_f: float = 0.5
    k_m: float = 3.0
    k_e: float = 1.0
    kp: float = 0.6
    ki: float = 0.06
    period_s: float = 0.02

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class StepResponse:
    t: FloatArray  # s
    force: FloatArray  # N
    command: FloatArray  # controller output
    setpoint: float


def step_response(
    params: ForceLoopParams | None = None,
    *,
    fuzzy: bool = True,
    setpoint_n: float = 10.0,
    duration_s: float = 10.0,
    disturbance_sd_nm: float = 0.0,
    seed: int = 0,
) -> StepResponse:
    """Simulate a force step of ``setpoint_n`` through the loop of Fig. 4.

    Parameters
    ----------
    params : ForceLoopParams, optional
    fuzzy : bool
        With the fuzzy PI tuner (Fig. 7(b), solid lines of Fig. 8) or the PI alone.
    setpoint_n : float
        Step height, N.
    duration_s : float
        Simulated time, s.
    disturbance_sd_nm : float
        Standard deviation of a Gaussian torque disturbance held over each
        period, Nm (Fig. 8).
    seed : int
        Seed of the disturbance.
    """
    p = params if params is not None else ForceLoopParams()
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    if not disturbance_sd_nm >= 0:
        raise ValueError(f"disturbance_sd_nm must be >= 0, got {disturbance_sd_nm!r}")
    if not math.isfinite(setpoint_n) or setpoint_n == 0.0:
        raise ValueError(f"setpoint_n must be finite and non-zero, got {setpoint_n!r}")
    # exact ZOH discretization of x = [theta, theta'], x' = A x + B tau
    a = np.array([[0.0, 1.0], [0.0, -p.b_f / p.h11]])
    b = np.array([[0.0], [1.0 / p.h11]])
    m = np.zeros((3, 3))
    m[:2, :2] = a
    m[:2, 2:] = b
    em = expm(m * p.period_s)
    ad, bd = em[:2, :2], em[:2, 2]
    scale = 2.0 / abs(setpoint_n)  # the step's error is LP on the tuner's universe
    tuner = FuzzyPITuner(p.kp, p.ki, error_scale=scale, change_scale=40.0 * scale, enabled=fuzzy)
    n = round(duration_s / p.period_s) + 1
    rng = np.random.default_rng(seed)
    x = np.zeros(2)
    t = np.arange(n, dtype=np.float64) * p.period_s
    force = np.zeros(n)
    command = np.zeros(n)
    for k in range(n):
        f = p.k_e * x[0]
        force[k] = f
        u = tuner.step(setpoint_n - f, p.period_s)
        command[k] = u
        tau = p.k_m * u + disturbance_sd_nm * float(rng.standard_normal())
        x = ad @ x + bd * tau
    return StepResponse(t=t, force=force, command=command, setpoint=float(setpoint_n))


def step_metrics(resp: StepResponse, settle_band: float = 0.05) -> dict[str, float]:
    """Rise time (10-90 %), overshoot (%), settling time (band) and RMS error after settling."""
    y = resp.force / resp.setpoint
    t = resp.t
    i10 = int(np.argmax(y >= 0.1))
    i90 = int(np.argmax(y >= 0.9))
    rise = float(t[i90] - t[i10]) if y.max() >= 0.9 else float("inf")
    overshoot = max(0.0, float(y.max() - 1.0)) * 100.0
    outside = np.nonzero(np.abs(y - 1.0) > settle_band)[0]
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else 0.0
    half = t >= t[-1] / 2.0
    rms = float(np.sqrt(np.mean((resp.force[half] - resp.setpoint) ** 2)))
    return {
        "rise_time_s": rise,
        "overshoot_pct": overshoot,
        "settling_time_s": settle,
        "rms_error_late_n": rms,
    }


def saturation_df(ratio: npt.ArrayLike) -> FloatArray:
    """Describing function of a unit-slope saturation, eq. (13): ``ratio = S / a``."""
    r = np.asarray(ratio, dtype=np.float64)
    rc = np.clip(r, 0.0, 1.0)
    val = (2.0 / np.pi) * (np.arcsin(rc) + rc * np.sqrt(1.0 - rc * rc))
    return np.asarray(np.where(r >= 1.0, 1.0, np.minimum(1.0, val)), dtype=np.float64)


def describing_function(
    params: ForceLoopParams | None = None,
    *,
    amplitudes_n: npt.ArrayLike | None = None,
    frequencies_hz: npt.ArrayLike | None = None,
    contact_stiffnesses: tuple[float, ...] = (0.5, 1.0, 2.0, 5.0),
) -> dict[str, object]:
    """The fuzzy PI's describing function against ``-1/G`` (paper 001, eqs. 10-13, Fig. 9).

    ``N(a, w) = C_L(w) + C_F(a, w)`` with ``C_L = K_P + K_I / (j w)`` (eq. 11; the
    printed form drops the ``j``) and ``C_F = k1 ssp(a) + k2 ssi(a / w) / (j w)``
    (eq. 12) where ``k1 = K_P``, ``k2 = K_I`` are the tuner's largest added gains
    and the saturation limits ``S_P = K_P``, ``S_I = K_I`` (Sec. II-D). The loop
    is ``G = K_M K_E / (h11 s^2 + b_f s)``; harmonic balance ``1 + N G = 0``.

    Returns
    -------
    dict
        ``amplitudes_n``, ``frequencies_hz``; ``n_re``, ``n_im`` (amplitude x
        frequency); ``minus_inv_g`` per contact stiffness (``re``, ``im`` over
        frequency); ``stable`` per stiffness: whether every quasi-linear loop
        ``1 + N(a, w) G`` has its closed-loop poles in the left half plane;
        ``min_distance`` per stiffness: the least ``|N(a, w) + 1/G(j w)|``.
    """
    p = params if params is not None else ForceLoopParams()
    amps = np.asarray(
        amplitudes_n if amplitudes_n is not None else np.logspace(-1, 2, 13), dtype=np.float64
    )
    freqs = np.asarray(
        frequencies_hz if frequencies_hz is not None else np.logspace(-2, 1, 13), dtype=np.float64
    )
    if np.any(~(amps > 0)) or np.any(~(freqs > 0)):
        raise ValueError("amplitudes and frequencies must be > 0")
    w = 2.0 * np.pi * freqs
    ssp = saturation_df(p.kp / amps)[:, None]
    ssi = saturation_df(p.ki * w[None, :] / amps[:, None])
    jw = 1j * w[None, :]
    n_df = p.kp + p.ki / jw + p.kp * ssp + p.ki * ssi / jw
    out: dict[str, object] = {
        "amplitudes_n": amps.tolist(),
        "frequencies_hz": freqs.tolist(),
        "n_re": n_df.real.tolist(),
        "n_im": n_df.imag.tolist(),
        "minus_inv_g": {},
        "stable": {},
        "stable_sampled": {},
        "min_distance": {},
    }
    from sim.analysis.sampled_stability import one_joint_spectral_radius

    for k_e in contact_stiffnesses:
        if not k_e > 0:
            raise ValueError(f"contact stiffness must be > 0, got {k_e!r}")
        g = p.k_m * k_e / (p.h11 * (1j * w) ** 2 + p.b_f * 1j * w)
        minus_inv = -1.0 / g
        out["minus_inv_g"][str(k_e)] = {  # type: ignore[index]
            "re": minus_inv.real.tolist(),
            "im": minus_inv.imag.tolist(),
        }
        # quasi-linear loop per (a, w): h s^3 + b s^2 + K kp_eff s + K ki_eff (Routh)
        kp_eff = p.kp * (1.0 + ssp) * np.ones_like(ssi)
        ki_eff = p.ki * (1.0 + ssi)
        k = p.k_m * k_e
        stable = bool(np.all(p.b_f * k * kp_eff > p.h11 * k * ki_eff))
        out["stable"][str(k_e)] = stable  # type: ignore[index]
        out["stable_sampled"][str(k_e)] = (  # type: ignore[index]
            one_joint_spectral_radius(k_e, p, fuzzy=True) < 1.0
        )
        out["min_distance"][str(k_e)] = float(  # type: ignore[index]
            np.min(np.abs(n_df - minus_inv[None, :]))
        )
    return out
