"""Identification of the five-bar robot's friction and the held arm (station ``planar_hybrid``).

Before its trials the station drives the end point along a slow excursion over
the planned path (out and back with a cosine speed profile, with a small
oscillation across the path so both directions of the plane are excited) on a
joint-space PD, with the force loop and the friction compensation off. It
records per control period the encoder angles, the joint speeds, the joint
torques applied, the wrist force of the F/T sensor and the end point
(:class:`ExcursionRecording`). Two least-squares fits then give what the
controller uses and what the session reports:

* :func:`fit_friction`: the joint torque balance of the decoupled robot
  (paper 001, eqs. 2 and 4) per motor joint ``k``,
  ``tau_k - (J^T F)_k = h_kk theta_k'' + b_k theta_k' + tau_ck sign(theta_k')``
  (``F`` is the force the robot applies on the wrist); the controller gets the
  mean over both joints;
* :func:`fit_arm`: a linear end-point model of the held arm,
  ``F = F_0 + K (x - x_c) + B x' + M x''`` (``K``, ``B``, ``M`` general 2 x 2).
  The true arm is not of this form: joint springs about a rest posture seen
  through the arm's changing Jacobian, joint damping, a delayed stretch reflex
  with a threshold, and the arm's inertia, so a noise-free test still leaves an
  error (:func:`arm_truth` gives the linearisation at ``x_c`` the fit is
  compared with).

A fit that cannot be made (too few moving samples, a rank-deficient regressor,
negative friction) returns ``None``; the station then keeps the nominal
friction and raises an ``identification_failure`` event.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "MIN_MOVING_SAMPLES",
    "MIN_SPEED_RAD_S",
    "ArmFit",
    "ExcursionRecording",
    "FrictionFit",
    "arm_truth",
    "excursion_profile",
    "fit_arm",
    "fit_friction",
    "relative_error_percent",
]

FloatArray = npt.NDArray[np.float64]

#: Joint speeds below this are left out of the friction fit (stiction, sign flips), rad/s.
MIN_SPEED_RAD_S = 0.02
#: A fit needs at least this many samples (per fit) with the joint moving.
MIN_MOVING_SAMPLES = 40

_FIELDS = ("theta", "dtheta", "tau", "force", "end_point")


@dataclass(frozen=True)
class ExcursionRecording:
    """One identification excursion, sampled every ``dt`` (every array (n, 2)).

    Attributes
    ----------
    dt : float
        Control period, s.
    theta, dtheta : arrays
        Motor joint angles from the encoders (rad) and joint speeds (rad/s).
    tau : array
        Joint torques applied over the period that starts at the sample, Nm.
    force : array
        Wrist force of the F/T sensor, robot on hand, robot plane, N.
    end_point : array
        End point from the encoders, robot plane, m.
    l1, l4 : float
        The robot's link lengths for the Jacobian of eq. (6), m (its geometry,
        known by design).
    with_arm : bool
        Whether an arm was held (robot alone: no arm to fit).
    """

    dt: float
    theta: FloatArray
    dtheta: FloatArray
    tau: FloatArray
    force: FloatArray
    end_point: FloatArray
    l1: float
    l4: float
    with_arm: bool

    def __post_init__(self) -> None:
        if not (self.dt > 0 and self.l1 > 0 and self.l4 > 0):
            raise ValueError("dt, l1 and l4 must be > 0")
        n = self.theta.shape[0]
        for name in _FIELDS:
            a = getattr(self, name)
            if a.ndim != 2 or a.shape != (n, 2):
                raise ValueError(f"{name} must have shape ({n}, 2), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} must be finite")

    @property
    def n(self) -> int:
        return int(self.theta.shape[0])

    def as_dict(self) -> dict[str, Any]:
        """JSON-able (lists), for storing and replaying the test."""
        out: dict[str, Any] = {name: getattr(self, name).tolist() for name in _FIELDS}
        out.update(dt=self.dt, l1=self.l1, l4=self.l4, with_arm=self.with_arm)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ExcursionRecording:
        """Inverse of :meth:`as_dict`; wrong shapes or missing fields raise ``ValueError``."""
        missing = [k for k in (*_FIELDS, "dt", "l1", "l4", "with_arm") if k not in data]
        if missing:
            raise ValueError(f"identification recording lacks {', '.join(missing)}")
        arrays = {name: np.asarray(data[name], dtype=np.float64).reshape(-1, 2) for name in _FIELDS}
        return cls(
            dt=float(data["dt"]),
            l1=float(data["l1"]),
            l4=float(data["l4"]),
            with_arm=bool(data["with_arm"]),
            **arrays,
        )

    def jacobians(self) -> FloatArray:
        """Eq. (6) at every sample, (n, 2, 2)."""
        th1, th2 = self.theta[:, 0], self.theta[:, 1]
        jac = np.empty((self.n, 2, 2))
        jac[:, 0, 0] = -self.l1 * np.sin(th1)
        jac[:, 0, 1] = self.l4 * np.sin(th2)
        jac[:, 1, 0] = self.l1 * np.cos(th1)
        jac[:, 1, 1] = -self.l4 * np.cos(th2)
        return jac


@dataclass(frozen=True)
class FrictionFit:
    """Joint friction of eq. (4) per motor joint, its mean, and the joint inertia.

    The controller compensates with the mean over both joints (``b_f``,
    ``tau_c``): the robot's friction drifts joint by joint from trial to trial,
    so the part that carries over from the test to the trials is the common one.
    """

    joint_b_f: tuple[float, float]
    joint_tau_c: tuple[float, float]
    inertia: tuple[float, float]
    #: variance of the friction-and-inertia torque accounted for (the worse joint), %
    vaf_percent: float
    samples: int

    @property
    def b_f(self) -> float:
        return 0.5 * (self.joint_b_f[0] + self.joint_b_f[1])

    @property
    def tau_c(self) -> float:
        return 0.5 * (self.joint_tau_c[0] + self.joint_tau_c[1])

    def as_dict(self) -> dict[str, Any]:
        return {
            "b_f": self.b_f,
            "tau_c": self.tau_c,
            "joint_b_f": list(self.joint_b_f),
            "joint_tau_c": list(self.joint_tau_c),
            "inertia": list(self.inertia),
            "vaf_percent": self.vaf_percent,
            "samples": self.samples,
        }


@dataclass(frozen=True)
class ArmFit:
    """Linear end-point model of the held arm about ``center``, robot on hand."""

    center: tuple[float, float]
    offset: tuple[float, float]
    stiffness: tuple[tuple[float, float], tuple[float, float]]
    damping: tuple[tuple[float, float], tuple[float, float]]
    mass: tuple[tuple[float, float], tuple[float, float]]
    vaf_percent: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "center": list(self.center),
            "offset": list(self.offset),
            "stiffness": [list(r) for r in self.stiffness],
            "damping": [list(r) for r in self.damping],
            "mass": [list(r) for r in self.mass],
            "vaf_percent": self.vaf_percent,
        }

    def force(self, position: npt.ArrayLike, velocity: npt.ArrayLike) -> FloatArray:
        """Quasi-static force the model predicts at ``position`` and ``velocity`` (no ``M``)."""
        dx = np.asarray(position, dtype=np.float64) - np.asarray(self.center)
        v = np.asarray(velocity, dtype=np.float64)
        k, b = np.asarray(self.stiffness), np.asarray(self.damping)
        return np.asarray(np.asarray(self.offset) + k @ dx + b @ v, dtype=np.float64)


def excursion_profile(t: FloatArray, cycles_s: tuple[float, ...]) -> FloatArray:
    """Share of the path reached over successive out-and-back cycles (0 -> 1 -> 0 each).

    Each cycle has a cosine speed profile over its duration (``cycles_s``, s):
    cycles of different length give the friction fit different speeds.
    """
    if not cycles_s or not all(c > 0 for c in cycles_s):
        raise ValueError("cycles_s must be non-empty durations > 0")
    u = np.zeros_like(t, dtype=np.float64)
    start = 0.0
    for c in cycles_s:
        inside = (t >= start) & (t <= start + c)
        u[inside] = 0.5 * (1.0 - np.cos(2.0 * math.pi * (t[inside] - start) / c))
        start += c
    return u


def _vaf(y: FloatArray, resid: FloatArray) -> float:
    var = float(np.var(y))
    return float(100.0 * (1.0 - np.var(resid) / var)) if var > 0 else 0.0


def _period_means(rec: ExcursionRecording) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per period ``i -> i+1``: mean speed, mean acceleration, torque applied, mean force."""
    v = 0.5 * (rec.dtheta[1:] + rec.dtheta[:-1])
    a = (rec.dtheta[1:] - rec.dtheta[:-1]) / rec.dt
    f = 0.5 * (rec.force[1:] + rec.force[:-1])
    return v, a, rec.tau[:-1], f


def fit_friction(rec: ExcursionRecording) -> FrictionFit | None:
    """Least-squares ``h_kk``, ``b_k``, ``tau_ck`` of each motor joint from one excursion.

    The torque the wrist force takes (``J^T F`` at the period's start and end,
    averaged) is removed from the applied torque; what is left is the robot's
    own inertia and friction, joint by joint (eq. 2: the inertia is diagonal).
    Samples slower than :data:`MIN_SPEED_RAD_S` are left out. None when a joint
    has too few moving samples, its regressor is rank-deficient, or a fitted
    value is not physical (negative friction, non-positive inertia).
    """
    if rec.n < 3:
        return None
    v, a, tau, _ = _period_means(rec)
    jac = rec.jacobians()
    jt_f = np.einsum("nji,nj->ni", jac, rec.force)  # J^T F per sample
    y_all = tau - 0.5 * (jt_f[1:] + jt_f[:-1])
    coefs: list[tuple[float, float, float]] = []
    vafs: list[float] = []
    samples = 0
    for k in range(2):
        moving = np.abs(v[:, k]) > MIN_SPEED_RAD_S
        m = int(np.count_nonzero(moving))
        if m < MIN_MOVING_SAMPLES:
            return None
        x = np.column_stack([a[moving, k], v[moving, k], np.sign(v[moving, k])])
        if np.linalg.matrix_rank(x) < 3:
            return None
        y = y_all[moving, k]
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        h, b_f, tau_c = (float(c) for c in coef)
        if not (b_f >= 0.0 and tau_c >= 0.0 and h > 0.0):
            return None
        coefs.append((h, b_f, tau_c))
        vafs.append(_vaf(y, y - x @ coef))
        samples += m
    return FrictionFit(
        joint_b_f=(coefs[0][1], coefs[1][1]),
        joint_tau_c=(coefs[0][2], coefs[1][2]),
        inertia=(coefs[0][0], coefs[1][0]),
        vaf_percent=min(vafs),
        samples=samples,
    )


def fit_arm(rec: ExcursionRecording) -> ArmFit | None:
    """Least-squares linear end-point model of the held arm (or None without an arm or motion).

    End-point velocity is ``J theta'`` from the joint speeds, its acceleration
    the change per period; the regressors are ``1``, ``x - x_c``, ``x'`` and
    ``x''`` (``x_c`` the mean end point), one fit per force component.
    """
    if not rec.with_arm or rec.n < 3:
        return None
    jac = rec.jacobians()
    vel = np.einsum("nij,nj->ni", jac, rec.dtheta)
    acc = (vel[1:] - vel[:-1]) / rec.dt
    v = 0.5 * (vel[1:] + vel[:-1])
    pos = 0.5 * (rec.end_point[1:] + rec.end_point[:-1])
    f = 0.5 * (rec.force[1:] + rec.force[:-1])
    moving = np.hypot(v[:, 0], v[:, 1]) > 1e-3
    if int(np.count_nonzero(moving)) < MIN_MOVING_SAMPLES:
        return None
    center = pos.mean(axis=0)
    x = np.column_stack([np.ones(pos.shape[0]), pos - center, v, acc])
    if np.linalg.matrix_rank(x) < x.shape[1]:
        return None
    coef, *_ = np.linalg.lstsq(x, f, rcond=None)  # (7, 2): column j is force component j
    resid = f - x @ coef
    vaf = min(_vaf(f[:, 0], resid[:, 0]), _vaf(f[:, 1], resid[:, 1]))

    def block(rows: slice) -> tuple[tuple[float, float], tuple[float, float]]:
        m = coef[rows].T  # (2 force components, 2 regressors)
        return (float(m[0, 0]), float(m[0, 1])), (float(m[1, 0]), float(m[1, 1]))

    return ArmFit(
        center=(float(center[0]), float(center[1])),
        offset=(float(coef[0, 0]), float(coef[0, 1])),
        stiffness=block(slice(1, 3)),
        damping=block(slice(3, 5)),
        mass=block(slice(5, 7)),
        vaf_percent=vaf,
    )


def arm_truth(
    point: npt.ArrayLike,
    shoulder: tuple[float, float],
    upper_m: float,
    fore_m: float,
    joint_stiffness: float,
    joint_damping: float,
    rest_angles: tuple[float, float] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """End-point stiffness and damping of the true arm linearised at ``point`` (reporting only).

    Damping ``J_a^-T D_q J_a^-1`` with ``J_a`` the arm's Jacobian at the posture
    that puts the wrist at ``point``. Stiffness: without ``rest_angles``
    ``J_a^-T K_q J_a^-1``; with them the derivative at ``point`` of the static
    force that holds the springs, ``F(x) = J_a(q)^-T K_q (q - q_rest)`` (central
    differences, 1 mm), so the springs' preload seen through the changing
    Jacobian is in it. The stretch reflex and the curvature over the excursion
    are left out: they are what the linear fit cannot represent.
    """
    from sim.plants.five_bar import arm_inverse_kinematics

    def jac_at(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        sh, el = arm_inverse_kinematics(x, shoulder, upper_m, fore_m)
        s1, c1 = math.sin(sh), math.cos(sh)
        s12, c12 = math.sin(sh + el), math.cos(sh + el)
        ja = np.array(
            [
                [-upper_m * s1 - fore_m * s12, -fore_m * s12],
                [upper_m * c1 + fore_m * c12, fore_m * c12],
            ]
        )
        return ja, np.array([sh, el])

    x0 = np.asarray(point, dtype=np.float64)
    ja, _ = jac_at(x0)
    inv = np.linalg.inv(ja)
    d = inv.T @ (joint_damping * np.eye(2)) @ inv
    if rest_angles is None:
        k = inv.T @ (joint_stiffness * np.eye(2)) @ inv
    else:
        rest = np.asarray(rest_angles, dtype=np.float64)
        h = 1e-3
        k = np.empty((2, 2))
        for j in range(2):
            cols = []
            for sign in (1.0, -1.0):
                x = x0.copy()
                x[j] += sign * h
                jx, q = jac_at(x)
                cols.append(np.linalg.solve(jx.T, joint_stiffness * (q - rest)))
            k[:, j] = (cols[0] - cols[1]) / (2.0 * h)
    return np.asarray(k, dtype=np.float64), np.asarray(d, dtype=np.float64)


def relative_error_percent(fitted: npt.ArrayLike, true: npt.ArrayLike) -> float:
    """``100 ||fitted - true|| / ||true||`` (Frobenius for matrices); 0 when both are zero."""
    f = np.asarray(fitted, dtype=np.float64)
    t = np.asarray(true, dtype=np.float64)
    norm = float(np.linalg.norm(t))
    diff = float(np.linalg.norm(f - t))
    if norm == 0.0:
        return 0.0 if diff == 0.0 else 100.0
    return 100.0 * diff / norm
