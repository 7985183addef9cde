"""Stability of paper 001's force loop with sampling (ZOH, 50 Hz) across contact stiffness.

The continuous-time check of :func:`sim.analysis.force_loop.describing_function`
(Routh on ``h s^3 + b s^2 + K kp s + K ki``) cannot fail: the contact stiffness
``K = K_M K_E`` multiplies both sides of its inequality and cancels, so it says
"stable" at any ``K_E``. A PI loop closed at 50 Hz through a zero-order hold
is not: its loop gain grows with ``K_E`` while the sample-and-hold phase lag
(half a period plus the integrator's) does not shrink, so past some ``K_E`` a
pole leaves the unit circle. This module analyses that sampled loop.

Two models are analysed, each discretised exactly (ZOH) over the period:

* :func:`one_joint_loop`: eq. (9)'s joint ``1 / (h11 s^2 + b_f s)`` with the
  contact as a gain ``F = K_E theta`` (Fig. 4, no reaction on the joint), the
  model of :mod:`sim.analysis.force_loop`;
* :func:`station_loop`: the five-bar robot of station ``planar_hybrid`` at the
  start of a path, linearised there: its 2 x 2 joint inertia (eq. 2, from the
  MuJoCo model), viscous friction and the controller's friction compensation
  (one sample old), a contact spring ``K_E`` (N/m) along the path tangent that
  pushes back on the robot, the tangential force PI of eq. (8) and the normal
  position PI of the baseline (``K_s``) through ``J^T``. Coulomb friction and its
  compensation are left out (they cancel to first order while the joint moves);
  the F/T sensor is taken to read the spring force (the 0.1 kg clamp's inertia
  is neglected).

For the fuzzy PI tuner, the describing function of eq. (12) (saturations ``S_P
= K_P``, ``S_I = K_I``) gives, per error amplitude ``a``, the quasi-linear gains
``K_P (1 + ssp(a))`` and ``K_I (1 + ssi(a))``; the sampled loop is stable in the
describing-function sense when every quasi-linear loop is (the small-amplitude
one, ``2 K_P``, ``2 K_I``, is the worst).

:func:`simulate_station_contact` is the validation: the MuJoCo robot of the
station, the station's own :class:`sim.control.hybrid.HybridController` at
50 Hz (with its Coulomb friction, compensation and torque limit), pushing on a
contact spring applied at the clamp on every 4 ms physics step; it reports
whether the force loop diverged. :func:`stability_boundary` finds, by
bisection in ``log K_E``, where a predicate of ``K_E`` turns from stable to
unstable, for the analysis and for the simulation alike.

Fig. 9 of paper 001: the stable range (here the largest stable ``K_P`` at the
paper's ratio ``K_I / K_P = 0.1``) shrinks as ``K_E`` grows:
:func:`max_stable_kp`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

from sim.analysis.force_loop import ForceLoopParams, saturation_df

if TYPE_CHECKING:
    from sim.control.hybrid import HybridGains

__all__ = [
    "ContactRun",
    "StationLoop",
    "max_stable_kp",
    "one_joint_loop",
    "one_joint_spectral_radius",
    "simulate_station_contact",
    "stability_boundary",
    "station_loop",
    "station_spectral_radius",
    "sweep",
]

FloatArray = npt.NDArray[np.float64]


def _zoh(a: FloatArray, b: FloatArray, period_s: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretisation of ``x' = A x + B u`` over ``period_s``."""
    n, m = a.shape[0], b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    em = expm(big * period_s)
    return em[:n, :n], em[:n, n:]


def _radius(m: FloatArray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(m))))


# ---------------------------------------------------------------- one joint (Fig. 4)
def one_joint_loop(
    params: ForceLoopParams | None = None, *, kp: float | None = None, ki: float | None = None
) -> FloatArray:
    """Closed-loop state matrix of the sampled one-joint loop, state ``[theta, theta', I]``.

    The PI is the one of :class:`sim.control.fuzzy.FuzzyPITuner` (integral updated
    before the output: ``u_k = (K_P + K_I T) e_k + I_k``); the torque ``K_M u`` is
    held over the period ``T``; ``F = K_E theta`` (no reaction, as in Fig. 4).
    """
    p = params if params is not None else ForceLoopParams()
    kp = p.kp if kp is None else kp
    ki = p.ki if ki is None else ki
    a = np.array([[0.0, 1.0], [0.0, -p.b_f / p.h11]])
    b = np.array([[0.0], [1.0 / p.h11]])
    ad, bd = _zoh(a, b, p.period_s)
    t = p.period_s
    # e = -K_E theta (set point 0); u = (kp + ki T) e + I; I+ = I + ki T e
    c = np.array([-p.k_e, 0.0])
    m = np.zeros((3, 3))
    m[:2, :2] = ad + p.k_m * (kp + ki * t) * bd @ c[None, :]
    m[:2, 2] = p.k_m * bd[:, 0]
    m[2, :2] = ki * t * c
    m[2, 2] = 1.0
    return m


def one_joint_spectral_radius(
    k_e: float, params: ForceLoopParams | None = None, *, fuzzy: bool = False
) -> float:
    """Largest closed-loop pole modulus at contact stiffness ``k_e`` (> 1: unstable).

    ``fuzzy=True`` takes the worst quasi-linear loop of the tuner's describing
    function over error amplitudes 0.01..100 N (see the module docstring).
    """
    p = params if params is not None else ForceLoopParams()
    q = ForceLoopParams(**{**p.__dict__, "k_e": float(k_e)})
    if not fuzzy:
        return _radius(one_joint_loop(q))
    return max(_radius(one_joint_loop(q, kp=kp, ki=ki)) for kp, ki in _df_gains(q.kp, q.ki))


def _df_gains(kp: float, ki: float, n: int = 25) -> list[tuple[float, float]]:
    """Quasi-linear gains of the fuzzy PI's describing function (eq. 12) over amplitude.

    ``ssi`` depends on ``a / w`` as well; it is taken at its largest (1), the
    conservative choice, since the sampled loop's critical frequency is fixed.
    """
    amps = np.logspace(-2, 2, n)
    ssp = saturation_df(kp / amps)
    return [(kp * (1.0 + float(s)), ki * 2.0) for s in ssp]


# ------------------------------------------------------------- the station's robot
@dataclass(frozen=True)
class StationLoop:
    """The linearised robot of station ``planar_hybrid`` at one pose (see :func:`station_loop`).

    ``inertia`` (2 x 2, kg m^2), ``jacobian`` (2 x 2, m/rad), ``tangent`` and
    ``normal`` (unit, robot plane), ``b_f`` (Nm s/rad), ``period_s``.
    """

    inertia: FloatArray
    jacobian: FloatArray
    tangent: FloatArray
    normal: FloatArray
    b_f: float
    period_s: float


def station_loop(trajectory: str = "straight", direction: str = "cw") -> StationLoop:
    """The station's robot linearised at the start of ``trajectory`` (nominal friction)."""
    from sim.paths import planar_path
    from sim.plants.five_bar import FiveBarParams, inverse_kinematics, jacobian, joint_inertia

    robot = FiveBarParams()
    path = planar_path(trajectory, direction)
    th1, th2 = inverse_kinematics(path.start, robot)
    return StationLoop(
        inertia=joint_inertia(th1, th2, robot),
        jacobian=jacobian(th1, th2, robot),
        tangent=np.asarray(path.tangents[0], dtype=np.float64),
        normal=np.asarray(path.normals[0], dtype=np.float64),
        b_f=robot.b_f,
        period_s=0.02,
    )


def _station_matrix(
    loop: StationLoop,
    k_e: float,
    *,
    kp: float,
    ki: float,
    k_s: float,
    kp_n: float,
    ki_n: float,
    compensation: bool,
    sensor_lag_s: float,
    clamp_mass_kg: float,
) -> FloatArray:
    """Closed-loop state matrix, state ``[x_k (4), z_k (4), I_f, I_n, tau_{k-1} (2)]``.

    ``x = [theta, theta']`` at the sample; ``z`` is the state ``sensor_lag_s``
    earlier, which the F/T sensor's reading describes (MuJoCo computes sensors
    before it integrates its last physics step, so the force read at a sample
    is one physics step old while the encoders are current).
    """
    h, jac, t, n = loop.inertia, loop.jacobian, loop.tangent, loop.normal
    hinv = np.linalg.inv(h)
    jt = jac.T @ t  # joint torque per N along t
    jn = jac.T @ n
    ct = t @ jac  # tangential end-point displacement per rad
    cn = n @ jac
    a = np.zeros((4, 4))
    a[:2, 2:] = np.eye(2)
    a[2:, :2] = -hinv @ np.outer(jt, ct) * k_e  # the spring pushes back on the robot
    a[2:, 2:] = -hinv * loop.b_f
    b = np.zeros((4, 2))
    b[2:, :] = hinv
    period = loop.period_s
    lag = min(max(sensor_lag_s, 0.0), period)
    phi1, gam1 = _zoh(a, b, period - lag)
    phi2, gam2 = _zoh(a, b, lag)
    dt = period
    # the sensor between link 4 and the clamp reads the spring force plus the
    # clamp's own inertial force: F = K_E ct theta + m_c ct theta'' (J-dot neglected)
    m_c = clamp_mass_kg
    # torque at the sample from s = [x (4), z (4), I_f, I_n, tau_prev (2)]:
    # f_meas = K_E ct theta_z + m_c ct H^-1 (tau_prev - b_f theta'_z - jt K_E ct theta_z)
    f_meas = np.zeros(12)
    f_meas[4:6] = k_e * ct - m_c * (ct @ hinv @ np.outer(jt, ct)) * k_e
    f_meas[6:8] = -m_c * loop.b_f * (ct @ hinv)
    f_meas[10:12] = m_c * (ct @ hinv)
    # e_f = -f_meas, u_f = (kp + ki dt) e_f + I_f; f_n = -K_s cn theta, u_n = ...
    k_tau = np.zeros((2, 12))
    k_tau += (kp + ki * dt) * np.outer(jt, -f_meas)
    k_tau[:, 0:2] += (kp_n + ki_n * dt) * np.outer(jn, -k_s * cn)
    k_tau[:, 8] += jt
    k_tau[:, 9] += jn
    if compensation:
        # b_f J^-1 t t^T J theta' (friction compensation for the motion along the path)
        k_tau[:, 2:4] += loop.b_f * np.linalg.inv(jac) @ np.outer(t, ct)
    m = np.zeros((12, 12))
    # z_{k+1} = phi1 x_k + gam1 tau_k;  x_{k+1} = phi2 z_{k+1} + gam2 tau_k
    zrow = np.zeros((4, 12))
    zrow[:, :4] = phi1
    zrow += gam1 @ k_tau
    m[4:8, :] = zrow
    m[:4, :] = phi2 @ zrow + gam2 @ k_tau
    m[8, :] = ki * dt * (-f_meas)
    m[8, 8] += 1.0
    m[9, 0:2] = ki_n * dt * (-k_s * cn)
    m[9, 9] = 1.0
    m[10:12, :] = k_tau
    return m


def station_spectral_radius(
    k_e: float,
    loop: StationLoop | None = None,
    *,
    kp: float = 0.6,
    ki: float = 0.06,
    k_s: float = 250.0,
    fuzzy: bool = False,
    compensation: bool = True,
    sensor_lag_s: float = 0.004,
    clamp_mass_kg: float = 0.1,
) -> float:
    """Largest closed-loop pole modulus of the station's sampled force loop at ``k_e`` N/m.

    The normal position loop is the PI baseline's (``K_P``, ``K_I`` on ``K_s``
    times the lateral error). ``fuzzy=True`` puts the tuner's describing-function
    gains (worst over amplitude) on the force loop only.
    """
    if not k_e > 0:
        raise ValueError(f"k_e must be > 0, got {k_e!r}")
    lp = loop if loop is not None else station_loop()
    gains = _df_gains(kp, ki) if fuzzy else [(kp, ki)]
    return max(
        _radius(
            _station_matrix(
                lp,
                k_e,
                kp=g_p,
                ki=g_i,
                k_s=k_s,
                kp_n=kp,
                ki_n=ki,
                compensation=compensation,
                sensor_lag_s=sensor_lag_s,
                clamp_mass_kg=clamp_mass_kg,
            )
        )
        for g_p, g_i in gains
    )


# ------------------------------------------------------------------ MuJoCo check
@dataclass(frozen=True)
class ContactRun:
    """One simulated push on a contact spring: the force history and the verdict."""

    k_e: float
    diverged: bool  # the error's envelope grows (or the run blew up)
    growth_per_s: float  # growth rate of the error's envelope after 2 s, 1/s
    peak_error_n: float  # largest |F - F_d|, N
    force: FloatArray  # measured tangential force per period, N


def simulate_station_contact(
    k_e: float,
    *,
    controller: str = "pi",
    kp: float = 0.6,
    ki: float = 0.06,
    desired_n: float = 10.0,
    duration_s: float = 8.0,
    trajectory: str = "straight",
    compensation: bool = True,
    coulomb_nm: float | None = None,
    fine_integration: bool = False,
    gains: HybridGains | None = None,
) -> ContactRun:
    """The station's force loop at 50 Hz against a contact spring of ``k_e`` N/m (MuJoCo).

    ``gains``: the controller's gains as a station gives them (its identified friction,
    e.g. ``PlanarHybridStation(...).controller.gains``); then ``kp``, ``ki`` and
    ``compensation`` are not used. Default: the paper's PI with the nominal friction.

    The five-bar robot (nominal friction, robot alone) starts at the path's start;
    a spring of stiffness ``k_e`` anchored there acts on the clamp along the path
    tangent, updated on every physics step. Each 20 ms the station's controller
    reads the encoders and the F/T sensor (no noise) and sets the motor torques
    (held) with the desired tangential force ``desired_n``. Diverged: the
    envelope of the force error (its peak per 0.5 s, after the first 2 s) grows,
    i.e. the slope of its logarithm is >= 0, or the run blew up.
    """
    from sim.control.hybrid import HybridController, HybridGains
    from sim.paths import planar_path
    from sim.plants.five_bar import GEAR_RATIO, FiveBarParams, build_five_bar, set_pose

    if not k_e > 0:
        raise ValueError(f"k_e must be > 0, got {k_e!r}")
    if controller not in ("pi", "fuzzy"):
        raise ValueError(f"controller must be 'pi' or 'fuzzy', got {controller!r}")
    robot = FiveBarParams() if coulomb_nm is None else FiveBarParams(tau_c=coulomb_nm)
    path = planar_path(trajectory, "cw")
    model = build_five_bar(robot)
    if fine_integration:
        model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
        model.opt.timestep = 0.001
    data = mujoco.MjData(model)
    set_pose(model, data, path.start, robot)
    if gains is None:
        gains = (
            HybridGains(kp=kp, ki=ki)
            if compensation
            else HybridGains(kp=kp, ki=ki, friction_b_f=0.0, friction_tau_c=0.0)
        )
    ctl = HybridController(path, robot, controller, gains)  # type: ignore[arg-type]
    q = (model.joint("theta1").qposadr[0], model.joint("theta2").qposadr[0])
    v = (model.joint("theta1").dofadr[0], model.joint("theta2").dofadr[0])
    motors = (model.actuator("motor1").id, model.actuator("motor2").id)
    f_adr = model.sensor("ft_force").adr[0]
    site = model.site("ft_site").id
    clamp = model.body("clamp").id
    anchor = np.array([*path.start, 0.0])
    tangent = np.array([*path.tangents[0], 0.0])
    period = 0.02
    nsub = max(1, round(period / model.opt.timestep))
    n = round(duration_s / period)
    force = np.full(n, np.nan)
    for k in range(n):
        th = (float(data.qpos[q[0]]), float(data.qpos[q[1]]))
        dth = (float(data.qvel[v[0]]), float(data.qvel[v[1]]))
        raw = data.sensordata[f_adr : f_adr + 3]
        rot = data.site_xmat[site].reshape(3, 3)
        f_world = rot @ raw
        out = ctl.step(th, dth, (float(f_world[0]), float(f_world[1])), desired_n)
        force[k] = out.force_t_n
        if not math.isfinite(out.force_t_n) or abs(out.force_t_n) > 1e4:
            break
        data.ctrl[motors[0]] = out.tau[0] / GEAR_RATIO
        data.ctrl[motors[1]] = out.tau[1] / GEAR_RATIO
        for _ in range(nsub):
            mujoco.mj_kinematics(model, data)  # the spring acts on the clamp where it is now
            disp = float((data.xpos[clamp] - anchor) @ tangent)
            data.xfrc_applied[clamp, :3] = -k_e * disp * tangent
            mujoco.mj_step(model, data)
    err = np.abs(force - desired_n)
    growth = _envelope_growth(err, period)
    held = bool(np.isfinite(growth)) and float(err[-round(0.5 / period) :].max()) > abs(desired_n)
    return ContactRun(
        k_e=float(k_e),
        diverged=not growth < 0.0 or held,
        growth_per_s=growth,
        peak_error_n=float(np.nanmax(err)) if np.any(np.isfinite(err)) else math.inf,
        force=force,
    )


def _envelope_growth(err: FloatArray, period_s: float, skip_s: float = 2.0) -> float:
    """Growth rate (1/s) of the error's envelope: slope of log(peak per 0.5 s) after ``skip_s``.

    ``inf`` when the run blew up (a non-finite sample).
    """
    if not np.all(np.isfinite(err)):
        return math.inf
    w = max(1, round(0.5 / period_s))
    start = round(skip_s / period_s)
    peaks = np.array([err[i : i + w].max() for i in range(start, err.size - w + 1, w)])
    if peaks.size < 3:
        raise ValueError("the run is too short to measure the envelope's growth")
    t = np.arange(peaks.size) * w * period_s
    slope = np.polyfit(t, np.log(peaks + 1e-9), 1)[0]
    return float(slope)


# ------------------------------------------------------------------- boundaries
def stability_boundary(
    stable: Callable[[float], bool],
    lo: float,
    hi: float,
    *,
    rel_tol: float = 0.02,
    n_scan: int = 25,
) -> float:
    """Where ``stable`` first turns False between ``lo`` and ``hi`` (log scale).

    Scans ``n_scan`` log-spaced points for the first unstable one, then bisects
    between it and the stable point before it to ``rel_tol``. Returns ``inf``
    when every scanned point is stable; ``stable(lo)`` must hold.
    """
    if not 0 < lo < hi:
        raise ValueError(f"need 0 < lo < hi, got {lo!r}, {hi!r}")
    if not stable(lo):
        raise ValueError(f"the loop is already unstable at the lower end {lo!r}")
    grid = np.geomspace(lo, hi, n_scan)
    prev = lo
    for x in grid[1:]:
        if not stable(float(x)):
            a, b = math.log(prev), math.log(float(x))
            while b - a > math.log1p(rel_tol):
                mid = 0.5 * (a + b)
                if stable(math.exp(mid)):
                    a = mid
                else:
                    b = mid
            return math.exp(0.5 * (a + b))
        prev = float(x)
    return math.inf


def max_stable_kp(
    k_e: float,
    stable: Callable[[float, float], bool],
    *,
    kp_lo: float = 0.01,
    kp_hi: float = 50.0,
    rel_tol: float = 0.02,
    n_scan: int = 25,
) -> float:
    """Largest ``K_P`` whose loop ``stable(k_e, kp)`` holds (Fig. 9's stable range ``(0, K_P*)``).

    ``stable`` takes the contact stiffness and ``K_P`` (the caller keeps
    ``K_I / K_P`` at the paper's 0.1).
    """
    return stability_boundary(
        lambda kp: stable(k_e, kp), kp_lo, kp_hi, rel_tol=rel_tol, n_scan=n_scan
    )


#: Stated tolerance of the validation: the analysis's boundary (in ``K_E`` at the
#: paper's gains, and in ``K_P`` at a given ``K_E``) within 30 % of the simulated
#: one. The analysis leaves out the numerical dissipation of the station's implicit
#: 4 ms physics step, so it errs on the safe side (measured: 18 % low in ``K_E``,
#: 18-27 % low in ``K_P``); with RK4 at 1 ms the gap in ``K_E`` is about 5 %.
BOUNDARY_TOLERANCE = 0.30


def analysis_stable(k_e: float, kp: float = 0.6) -> bool:
    """The sampled analysis's verdict for the station's loop as validated (no compensation)."""
    return station_spectral_radius(k_e, kp=kp, ki=0.1 * kp, compensation=False) < 1.0


def simulated_stable(k_e: float, kp: float = 0.6) -> bool:
    """The MuJoCo station's verdict in the analysis's conditions (no Coulomb, no compensation)."""
    run = simulate_station_contact(k_e, kp=kp, ki=0.1 * kp, compensation=False, coulomb_nm=0.0)
    return not run.diverged


def sweep(
    k_es: tuple[float, ...] = (30.0, 100.0, 300.0, 1000.0, 3000.0, 1e6),
    *,
    kp_sweep_k_es: tuple[float, ...] = (150.0, 600.0, 2400.0),
    simulate: bool = True,
) -> dict[str, object]:
    """The sampled analysis, the old continuous check and the MuJoCo station over ``k_es``.

    ``rows``: per ``K_E`` (N/m), the spectral radius of the sampled loop (PI,
    ``K_P = 0.6``), its verdict, the old check's verdict and the simulated one
    (no Coulomb friction and no compensation: the analysis's conditions) and,
    for the station as it runs (Coulomb friction and its compensation on), the
    analysis's radius and the simulated verdict. ``boundary``: predicted and
    simulated ``K_E`` where the loop turns unstable, and their relative gap.
    ``fig9``: the largest stable ``K_P`` (``K_I = 0.1 K_P``) per ``K_E`` of
    ``kp_sweep_k_es``, predicted and simulated.
    """
    from sim.analysis.force_loop import describing_function

    loop = station_loop()
    old = describing_function(contact_stiffnesses=k_es)["stable"]
    rows = []
    for k_e in k_es:
        rho = station_spectral_radius(k_e, loop, compensation=False)
        row: dict[str, object] = {
            "k_e_n_per_m": k_e,
            "spectral_radius": rho,
            "stable_sampled": rho < 1.0,
            "stable_continuous_old": bool(old[str(k_e)]),  # type: ignore[index]
            "spectral_radius_as_run": station_spectral_radius(k_e, loop, compensation=True),
        }
        if simulate and k_e <= 1e4:
            row["stable_simulated"] = simulated_stable(k_e)
            row["stable_simulated_as_run"] = not simulate_station_contact(k_e).diverged
        rows.append(row)
    out: dict[str, object] = {
        "model": "planar_hybrid robot at the start of 'straight', linearised; PI force loop "
        "K_P 0.6, K_I 0.06 at 50 Hz (ZOH); contact spring along the tangent",
        "tolerance": BOUNDARY_TOLERANCE,
        "rows": rows,
    }
    predicted = stability_boundary(analysis_stable, 10.0, 1e4)
    out["boundary"] = {"predicted_k_e": predicted}
    if simulate:
        simulated = stability_boundary(simulated_stable, 10.0, 1e4, rel_tol=0.03, n_scan=9)
        out["boundary"] = {
            "predicted_k_e": predicted,
            "simulated_k_e": simulated,
            "relative_gap": abs(predicted - simulated) / simulated,
        }
        fig9 = []
        for k_e in kp_sweep_k_es:
            fig9.append(
                {
                    "k_e_n_per_m": k_e,
                    "max_kp_predicted": max_stable_kp(k_e, lambda ke, kp: analysis_stable(ke, kp)),
                    "max_kp_simulated": max_stable_kp(
                        k_e, lambda ke, kp: simulated_stable(ke, kp), rel_tol=0.04, n_scan=9
                    ),
                }
            )
        out["fig9"] = fig9
    return out
