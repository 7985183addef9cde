"""ILC baselines beside paper 003's laws, and the phase-lead condition on the true plant.

* :class:`PType`: ``u_{k+1}(t) = u_k(t) + L e_k(t)``, the plainest ILC (Arimoto's
  P-type without the derivative); phase lead with ``lambda = 0``.
* :class:`RobustNormOptimal`: the norm-optimal update of :class:`sim.ilc.NormOptimal`
  relaxed by ``beta`` in (0, 1]: ``u_{k+1} = u_k + beta (G^T Q G + R)^-1 G^T Q e_k``.
  On a true plant ``G_t = G U`` the error evolves as ``e_{k+1} = (I - beta G_t
  L) e_k``; :meth:`RobustNormOptimal.monotone_on` checks ``||I - beta G_t L|| < 1``
  (monotone convergence in the 2-norm despite the model error), which a smaller
  ``beta`` widens.
* :class:`LiftedAdjoint`: the adjoint law of :class:`sim.ilc.Adjoint` with its gain
  checked against ``2 / ||G||^2`` of the lifted operator itself (the base class
  uses the frequency-response peak for LTI plants: valid for every trial length
  but conservative for short trials).

:func:`true_plant` builds, for a ``planar_fes`` station, the closed loop of its
PD and linearising controller around the *true* (hidden) patient: the true
muscle's activation dynamics and transport delay, its true recruitment curve
seen through the controller's inverse of the identified one (a gain, the slope
ratio at the torque the reference demands), the true passive elbow tone.
:func:`phase_lead_condition` evaluates paper 003's convergence condition
``|1 - L P(e^{jw}) e^{jw lambda}| < 1`` on it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.signal import cont2discrete

from sim.control.pd import PDController
from sim.ilc import Adjoint, NormOptimal, StateSpace

__all__ = [
    "LiftedAdjoint",
    "PType",
    "RobustNormOptimal",
    "compare_laws",
    "per_patient_phase_lead",
    "phase_lead_condition",
    "true_plant",
]

FloatArray = npt.NDArray[np.float64]


class PType:
    """P-type ILC ``u_{k+1} = u_k + L e_k`` (single channel or matching channels)."""

    def __init__(self, gain: float) -> None:
        if not gain >= 0 or not math.isfinite(gain):
            raise ValueError(f"gain must be >= 0 and finite, got {gain!r}")
        self.gain = float(gain)

    def update(self, u: npt.ArrayLike, e: npt.ArrayLike) -> FloatArray:
        u_arr = np.asarray(u, dtype=np.float64)
        e_arr = np.asarray(e, dtype=np.float64)
        if u_arr.shape != e_arr.shape:
            raise ValueError(f"u {u_arr.shape} and e {e_arr.shape} differ in shape")
        if not (np.all(np.isfinite(u_arr)) and np.all(np.isfinite(e_arr))):
            raise ValueError("u and e must be finite")
        return np.asarray(u_arr + self.gain * e_arr, dtype=np.float64)


class RobustNormOptimal:
    """Norm-optimal ILC relaxed by ``beta`` for robustness to model error (see module doc)."""

    def __init__(
        self,
        A: npt.ArrayLike,
        B: npt.ArrayLike,
        C: npt.ArrayLike,
        D: npt.ArrayLike,
        Q: npt.ArrayLike,
        R: npt.ArrayLike,
        *,
        beta: float = 0.5,
        n_samples: int | None = None,
    ) -> None:
        if not 0 < beta <= 1:
            raise ValueError(f"beta must lie in (0, 1], got {beta!r}")
        self.beta = float(beta)
        self.inner = NormOptimal(A, B, C, D, Q, R, n_samples=n_samples)

    def update(self, u: npt.ArrayLike, e: npt.ArrayLike) -> FloatArray:
        u_arr = np.asarray(u, dtype=np.float64)
        step = self.inner.update(u_arr, e) - u_arr
        return np.asarray(u_arr + self.beta * step, dtype=np.float64)

    def monotone_on(self, true_lifted: npt.ArrayLike) -> float:
        """``||I - beta G_t L||_2`` for the true lifted plant ``G_t``.

        At most 1: the error norm never grows (it is exactly 1 when some
        samples cannot be moved by any input, e.g. the first one with ``D = 0``).
        """
        g = np.asarray(true_lifted, dtype=np.float64)
        n = g.shape[0]
        op = self.inner.operator(n)
        if op is None:
            raise ValueError("trial too long for the lifted check")
        return float(np.linalg.norm(np.eye(n) - self.beta * g @ op, 2))


class LiftedAdjoint(Adjoint):
    """Adjoint ILC whose gain bound is ``2 / ||G||^2`` of the lifted ``G`` for the trial length."""

    def gain_bound(self, n: int) -> float:
        if n not in self._checked:
            norm = self.plant.operator_norm(n)
            self._checked[n] = float("inf") if norm == 0 else 2.0 / norm**2
        return self._checked[n]


# ---------------------------------------------------------------- the true plant
def _closed_loop(
    wn: float,
    inertia: float,
    damping: float,
    stiffness: float,
    gain: float,
    delay_samples: int,
    pd: PDController,
    dt: float,
) -> StateSpace:
    """``v -> theta`` through PD, ``gain`` x LAD with ``delay_samples`` of delay, the arm.

    Same sampling as :func:`sim.control.linearizing.closed_loop_model` (which is
    this with ``gain = 1``, no delay and no stiffness). States ``[a, a', theta,
    theta', v_{t-1}, xi_{t-1}, ..., xi_{t-d}]``.
    """
    a_c = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-(wn**2), -2 * wn, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [1.0 / inertia, 0.0, -stiffness / inertia, -damping / inertia],
        ]
    )
    b_c = np.array([[0.0], [gain * wn**2], [0.0], [0.0]])
    ad, bd, *_ = cont2discrete((a_c, b_c, np.eye(4), np.zeros((4, 1))), dt, method="zoh")
    kp, kd = pd.kp, pd.kd
    d = int(delay_samples)
    n = 5 + d
    a = np.zeros((n, n))
    b = np.zeros((n, 1))
    # xi_t = (kp + kd/dt) v_t - kd/dt v_{t-1} - kp theta - kd theta'
    xi_x = np.zeros(n)
    xi_x[2], xi_x[3], xi_x[4] = -kp, -kd, -kd / dt
    xi_v = kp + kd / dt
    a[:4, :4] = ad
    if d == 0:
        a[:4, :] += bd @ xi_x[None, :]
        b[:4, 0] = bd[:, 0] * xi_v
    else:
        a[:4, 4 + d] += bd[:, 0]  # the oldest demand drives the muscle
        a[5, :] = xi_x
        b[5, 0] = xi_v
        for k in range(1, d):
            a[5 + k, 4 + k] = 1.0
    b[4, 0] = 1.0
    c = np.zeros((1, n))
    c[0, 2] = 1.0
    return StateSpace(a, b, c, np.zeros((1, 1)))


def _torque_gain(station: Any, demand_nm: FloatArray) -> FloatArray:
    """Slope of the true extension torque per unit demand, through the controller's inverse."""
    from sim.muscle import HammersteinMuscle

    lin = station.linearizer
    true = HammersteinMuscle.from_params(station.patient.true_params)
    out = np.zeros(demand_nm.shape[0])
    h = 0.05
    for k, xi in enumerate(demand_nm):
        lo = lin.pulse_width(float(xi) - h, math.pi / 2, 0.0)
        hi = lin.pulse_width(float(xi) + h, math.pi / 2, 0.0)
        t_lo = true.peak_torque_nm * float(true.recruitment(lo))
        t_hi = true.peak_torque_nm * float(true.recruitment(hi))
        out[k] = (t_hi - t_lo) / (2 * h)
    return out


def true_plant(station: Any, *, angle_deg: int = 20, speed: str = "slow") -> dict[str, Any]:
    """The true closed loop of a ``planar_fes`` station, linearised about a reference.

    The torque demand along the reference is taken from the nominal model's
    response to it; the recruitment gain is the true torque's slope per unit
    demand there (its median over the samples where the triceps is recruited,
    with the 10th and 90th percentiles). Returns ``plant`` (median gain),
    ``plant_low``, ``plant_high``, the gains, the reference and the nominal plant.
    """
    from sim.plants.planar_arm import ROBOT_B_F, ROBOT_M_F, forearm_inertia
    from sim.stations.planar_fes import CONTROL_PERIOD_S

    ref = station._reference(angle_deg, speed)
    # deviations from the start (the loop is linear about it; the arm starts at rest)
    r = np.asarray(ref.elbow, dtype=np.float64) - float(ref.elbow[0])
    nominal: StateSpace = station.nominal_plant
    a, b, _, _ = nominal.at(0)
    x = np.zeros(a.shape[0])
    pd: PDController = station.pd
    dt = CONTROL_PERIOD_S
    xi = np.zeros(r.shape[0])
    v_prev = float(r[0])
    for t in range(r.shape[0]):
        v = float(r[t])
        xi[t] = pd.kp * (v - x[2]) + pd.kd * ((v - v_prev) / dt - x[3])
        x = a @ x + b[:, 0] * v
        v_prev = v
    # the triceps extends: flexion-positive angle, extension demand is -xi
    demand = -xi
    active = demand > 0.05
    gains = _torque_gain(station, demand[active]) if np.any(active) else np.zeros(1)
    gains = gains[gains > 0] if np.any(gains > 0) else np.array([0.0])
    true = station.patient.true_params
    wn = float(true["natural_frequency_rad_s"])
    delay = round(float(true["delay_s"]) / dt)
    inertia = forearm_inertia(station.arm) + ROBOT_M_F
    stiffness = float(station.patient.passive.stiffness_nm_per_rad)
    g_med, g_lo, g_hi = (float(np.percentile(gains, q)) for q in (50, 10, 90))

    def build(g: float) -> StateSpace:
        return _closed_loop(wn, inertia, ROBOT_B_F, stiffness, g, delay, pd, dt)

    return {
        "plant": build(g_med),
        "plant_low": build(g_lo),
        "plant_high": build(g_hi),
        "gain_median": g_med,
        "gain_p10": g_lo,
        "gain_p90": g_hi,
        "delay_samples": delay,
        "natural_frequency_rad_s": wn,
        "stiffness_nm_per_rad": stiffness,
        "reference": r,
        "nominal": nominal,
    }


def _freq_response(plant: StateSpace, w: FloatArray) -> npt.NDArray[np.complex128]:
    a, b, c, d = plant.at(0)
    eye = np.eye(a.shape[0])
    z = np.exp(1j * w)
    res = np.linalg.solve(
        z[:, None, None] * eye[None] - a[None], np.broadcast_to(b, (w.size, *b.shape))
    )
    return np.asarray((c[None] @ res + d[None])[:, 0, 0], dtype=np.complex128)


def phase_lead_condition(
    plant: StateSpace,
    gain: float,
    lead: int,
    *,
    dt: float = 0.025,
    band_hz: float | None = None,
    points: int = 2048,
) -> dict[str, float]:
    """Paper 003's ``|1 - L P(e^{jw}) e^{jw lambda}|`` over ``(0, band]`` (default Nyquist).

    Returns the largest value (``max_modulus``; < 1 everywhere: monotone
    convergence of every frequency), the fraction of the band where it is < 1,
    and the lowest frequency (Hz) where it is not (``inf`` if none).
    """
    nyquist = 0.5 / dt
    top = nyquist if band_hz is None else min(band_hz, nyquist)
    f = np.linspace(top / points, top, points)
    w = 2.0 * np.pi * f * dt
    p = _freq_response(plant, w)
    mod = np.abs(1.0 - gain * p * np.exp(1j * w * lead))
    bad = np.nonzero(mod >= 1.0)[0]
    return {
        "max_modulus": float(mod.max()),
        "fraction_below_one": float(np.mean(mod < 1.0)),
        "first_violation_hz": float(f[bad[0]]) if bad.size else math.inf,
        "band_hz": float(top),
    }


def compare_laws(
    truth: StateSpace,
    nominal: StateSpace,
    reference: FloatArray,
    *,
    trials: int = 10,
    gain: float = 0.2,
    lead: int = 35,
    beta: float = 0.5,
    q_weight: float = 100.0,
) -> dict[str, list[float]]:
    """RMS error per trial (rad) of five ILC laws designed on ``nominal``, run on ``truth``.

    Lifted simulation of the linear true plant from rest on every trial; the
    first trial's input is the reference itself. Laws: phase lead (paper 003
    eq. 9), P-type, adjoint (eq. 10, gain checked on the nominal plant),
    norm-optimal and its robust relaxation.
    """
    from sim.ilc import PhaseLead

    r = np.asarray(reference, dtype=np.float64)
    n = r.shape[0]
    g = truth.lifted(n)
    a, b, c, d = nominal.at(0)
    adj_gain = min(gain, 0.9 * Adjoint(nominal, 1.0e-9).gain_bound(n))
    laws: dict[str, Any] = {
        "phase_lead": PhaseLead(gain, lead),
        "p_type": PType(gain),
        "adjoint": Adjoint(nominal, adj_gain, n_samples=n),
        "norm_optimal": NormOptimal(a, b, c, d, q_weight, 1.0, n_samples=n),
        "robust_norm_optimal": RobustNormOptimal(a, b, c, d, q_weight, 1.0, beta=beta, n_samples=n),
    }
    out: dict[str, list[float]] = {}
    for name, law in laws.items():
        u = r.copy()
        rms = []
        for _ in range(trials):
            e = r - g @ u
            rms.append(float(np.sqrt(np.mean(e * e))))
            if not np.all(np.isfinite(e)) or rms[-1] > 1e3:
                break
            u = np.asarray(law.update(u, e), dtype=np.float64).reshape(n)
        out[name] = rms
    return out


def per_patient_phase_lead(
    preset: str = "chronic_stroke", patients: int = 5, *, band_hz: float = 2.0
) -> list[dict[str, Any]]:
    """Paper 003's phase-lead condition on each virtual patient's true plant.

    For patients ``0..patients-1`` of ``preset`` (:func:`sim.population.draw`),
    a ``planar_fes`` station with the protocol's default ``L`` and ``lambda``:
    the condition over ``(0, band_hz]`` on the true plant at the median and at
    the 10th/90th-percentile recruitment gains, and on the nominal plant.
    """
    from sim.population import draw
    from sim.protocol import PlanarFesProtocol
    from sim.stations.planar_fes import PlanarFesStation

    rows = []
    for k in range(patients):
        patient = draw(preset, k)
        station = PlanarFesStation(
            PlanarFesProtocol(), patient.arm(), k, context={"virtual_patient": patient.record()}
        )
        p = station.protocol
        tp = true_plant(station)
        row: dict[str, Any] = {
            "patient": k,
            "preset": preset,
            "gain_median": tp["gain_median"],
            "gain_p10": tp["gain_p10"],
            "gain_p90": tp["gain_p90"],
            "natural_frequency_rad_s": tp["natural_frequency_rad_s"],
            "delay_samples": tp["delay_samples"],
        }
        for key in ("plant", "plant_low", "plant_high", "nominal"):
            cond = phase_lead_condition(tp[key], p.ilc_gain, p.ilc_lead_samples, band_hz=band_hz)
            row[key] = cond
        row["holds_in_band"] = all(
            row[key]["max_modulus"] < 1.0 for key in ("plant", "plant_low", "plant_high")
        )
        rows.append(row)
    return rows
