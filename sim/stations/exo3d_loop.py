"""The closed loop of the 3-D FES station as the controller's model sees it (paper 003 eq. 12).

The closed-loop connection of the arm-exoskeleton system (11) and the feedback
controller, written as the discrete-time model

.. math::

    x(t+1) = f[x(t), v(t)], \\qquad q_u(t) = h[x(t)]                     \\quad (12)

at the 40 Hz stimulation rate, with the ILC input :math:`v` the feedback
reference of the two stimulated joints b and e. One period of ``f``:

1. PD feedback on b and e (paper 003 Fig. 18):
   :math:`\\tau^{pd}_j = K_{p,j}(v_j - q_j) + K_{d,j}(\\dot q^*_j - \\dot q_j)`;
2. desired activation :math:`w_b = \\mathrm{sat}(\\tau^{pd}_b / P_b)` (anterior
   deltoid, flexes b), :math:`w_e = \\mathrm{sat}(-\\tau^{pd}_e / P_e)` (triceps,
   extends e), ``sat`` to ``[0, w_max]``; the controller's inverse recruitment
   curve and the muscle's recruitment curve cancel in the model;
3. the identified linear activation dynamics :math:`\\omega_n^2/(s+\\omega_n)^2`
   with transport delay :math:`T_d < T` under zero-order hold, integrated
   exactly: during the first :math:`T_d` of the period the previous activation
   acts; the muscle torque over the period is the mean activation times
   :math:`P\\,F_m(\\vartheta, \\dot\\vartheta)` (eq. 5, ``F_m`` when identified);
4. the rigid-body dynamics of (11) (MuJoCo, a coarser time step than the
   plant's), with the patient's voluntary drive, stiffness and damping.

State ``x`` (16): MuJoCo ``qpos`` (5, tree order), ``qvel`` (5), the LAD states
``[a, a']`` of the deltoid and the triceps (4), and the previous period's
activations ``w`` (2). Output: ``[q_b, q_e]`` (the masked output of eq. 12:
``diag{0,1,0,0,1}`` keeps only the stimulated joints).

:meth:`Exo3dClosedLoop.linearize` gives the LTV system (16)-(17) along a
recorded trial analytically: chain rule through steps 1-3 and MuJoCo's
finite-difference transition Jacobians (``mjd_transitionFD``) for step 4.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

from sim.muscle import ForceLengthVelocity
from sim.plants.arm5 import joint_dof_indices, joint_qpos_indices

__all__ = ["N_STATES", "ActivationDynamics", "Exo3dClosedLoop", "MuscleModel"]

FloatArray = npt.NDArray[np.float64]

N_STATES = 16
_B, _E = 1, 4  # joint indices (order a..e)


@dataclass(frozen=True)
class MuscleModel:
    """The identified Hammerstein model of one stimulated muscle, as the controller uses it.

    Parameters
    ----------
    peak_torque_nm : float
        Torque at full activation, Nm.
    natural_frequency_rad_s, delay_s : float
        LAD natural frequency and transport delay (``delay_s`` below one period).
    max_activation : float
        Largest activation the pulse-width limit allows, ``IRC(pw_max)``.
    force_length_velocity : callable, optional
        ``F_m(angle, shortening_velocity)`` of eq. (5); ``None`` means 1.
    """

    peak_torque_nm: float
    natural_frequency_rad_s: float
    delay_s: float
    max_activation: float = 1.0
    force_length_velocity: Callable[[float, float], float] | None = None


@dataclass(frozen=True)
class ActivationDynamics:
    """Exact ZOH discretization of the LAD with a sub-period delay.

    ``z' = phi z + g_prev w_prev + g_now w`` and the period's mean activation
    ``m = c_z z + c_prev w_prev + c_now w`` for the state ``z = [a, a']``.
    """

    phi: FloatArray
    g_prev: FloatArray
    g_now: FloatArray
    c_z: FloatArray
    c_prev: float
    c_now: float

    @classmethod
    def discretize(cls, wn: float, delay_s: float, period_s: float) -> ActivationDynamics:
        if not 0.0 <= delay_s < period_s:
            raise ValueError("the model needs 0 <= delay < control period")
        a = np.array([[0.0, 1.0, 0.0], [-(wn**2), -2.0 * wn, 0.0], [1.0, 0.0, 0.0]])
        b = np.array([0.0, wn**2, 0.0])

        def zoh(h: float) -> tuple[FloatArray, FloatArray]:
            big = np.zeros((4, 4))
            big[:3, :3] = a
            big[:3, 3] = b
            e = expm(big * h)
            return e[:3, :3], e[:3, 3]

        e1, g1 = zoh(delay_s)
        e2, g2 = zoh(period_s - delay_s)
        full = e2 @ e1
        prev = e2 @ g1
        return cls(
            phi=full[:2, :2].copy(),
            g_prev=prev[:2].copy(),
            g_now=g2[:2].copy(),
            c_z=full[2, :2] / period_s,
            c_prev=float(prev[2] / period_s),
            c_now=float(g2[2] / period_s),
        )


class Exo3dClosedLoop:
    """Model of the closed loop (eq. 12) for one reference, and its linearization (16)-(17).

    Parameters
    ----------
    model : mujoco.MjModel
        The controller's arm model (:func:`sim.plants.arm5.build_arm5` with the
        identified parameters; a coarse ``timestep`` is enough).
    period_s : float
        Control period ``T``, s.
    qd_ref : (N, 5) array
        Reference joint rates, the feed-through of the PD's derivative term.
    drive : (N, 5) array
        The patient's voluntary drive per period (nominal, :meth:`VirtualPatient.drive`).
    kp, kd : (2,) arrays
        PD gains on b and e, Nm/rad and Nm s/rad.
    deltoid, triceps : MuscleModel
        Identified muscles.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        period_s: float,
        qd_ref: npt.ArrayLike,
        drive: npt.ArrayLike,
        kp: npt.ArrayLike,
        kd: npt.ArrayLike,
        deltoid: MuscleModel,
        triceps: MuscleModel,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.period_s = float(period_s)
        self.nsub = max(1, round(period_s / model.opt.timestep))
        self.qd_ref = np.asarray(qd_ref, dtype=np.float64)
        self.drive = np.asarray(drive, dtype=np.float64)
        if self.qd_ref.shape != self.drive.shape or self.qd_ref.shape[1:] != (5,):
            raise ValueError("qd_ref and drive must both be (N, 5)")
        self.kp = np.asarray(kp, dtype=np.float64)
        self.kd = np.asarray(kd, dtype=np.float64)
        self.muscles = (deltoid, triceps)
        self.lad = tuple(
            ActivationDynamics.discretize(m.natural_frequency_rad_s, m.delay_s, period_s)
            for m in self.muscles
        )
        self.qidx = joint_qpos_indices(model)  # a..e -> qpos address
        self.didx = joint_dof_indices(model)
        self.fes_ids = np.array([model.actuator(n).id for n in ("fes_deltoid", "fes_triceps")])
        self.vol_ids = np.array([model.actuator(f"vol_{j}").id for j in "abcde"])
        self.nq, self.nv = model.nq, model.nv
        # output rows: qpos of b and e
        self.C = np.zeros((2, N_STATES))
        self.C[0, self.qidx[_B]] = 1.0
        self.C[1, self.qidx[_E]] = 1.0
        self.D = np.zeros((2, 2))
        # sign of the joint rotation that shortens each muscle: deltoid flexes b,
        # triceps extends e
        self._sign = np.array([1.0, -1.0])

    @property
    def n_samples(self) -> int:
        return int(self.qd_ref.shape[0])

    # ------------------------------------------------------------------ pieces
    def _joint(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Angles and rates of b and e from the state."""
        q = x[self.qidx[[_B, _E]]]
        qd = x[self.nq + self.didx[[_B, _E]]]
        return q, qd

    def _pd(self, x: FloatArray, v: FloatArray, i: int) -> FloatArray:
        """Raw desired activations ``s tau_pd / P`` (before saturation), (2,)."""
        q, qd = self._joint(x)
        tau = self.kp * (v - q) + self.kd * (self.qd_ref[i, [_B, _E]] - qd)
        peak = np.array([m.peak_torque_nm for m in self.muscles])
        return np.asarray(self._sign * tau / peak)

    def _fm(self, x: FloatArray) -> FloatArray:
        q, qd = self._joint(x)
        out = np.ones(2)
        for k, m in enumerate(self.muscles):
            if m.force_length_velocity is not None:
                out[k] = m.force_length_velocity(float(q[k]), float(self._sign[k] * qd[k]))
        return out

    def _activation(self, x: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean activation per period and the next LAD states, for activations ``w``."""
        mean = np.zeros(2)
        z_next = np.zeros(4)
        for k, lad in enumerate(self.lad):
            z = x[10 + 2 * k : 12 + 2 * k]
            wp = x[14 + k]
            mean[k] = lad.c_z @ z + lad.c_prev * wp + lad.c_now * w[k]
            z_next[2 * k : 2 * k + 2] = lad.phi @ z + lad.g_prev * wp + lad.g_now * w[k]
        return mean, z_next

    def _saturate(self, raw: FloatArray) -> FloatArray:
        hi = np.array([m.max_activation for m in self.muscles])
        return np.asarray(np.clip(raw, 0.0, hi))

    def fes_torques(self, x: FloatArray, w: FloatArray) -> FloatArray:
        """Muscle torques (ctrl of ``fes_deltoid``, ``fes_triceps``, >= 0) for activations ``w``."""
        mean, _ = self._activation(x, w)
        peak = np.array([m.peak_torque_nm for m in self.muscles])
        return np.asarray(peak * np.clip(mean, 0.0, 1.0) * self._fm(x))

    def _mj_step(self, x: FloatArray, ctrl_fes: FloatArray, i: int) -> FloatArray:
        d = self.data
        d.qpos[:] = x[: self.nq]
        d.qvel[:] = x[self.nq : self.nq + self.nv]
        d.ctrl[self.fes_ids] = ctrl_fes
        d.ctrl[self.vol_ids] = self.drive[i]
        mujoco.mj_step(self.model, d, nstep=self.nsub)
        return np.concatenate([d.qpos, d.qvel])

    # ------------------------------------------------------------------ eq. (12)
    def initial_state(self, qpos: npt.ArrayLike) -> FloatArray:
        """The state at rest in pose ``qpos`` (MuJoCo order), no activation."""
        x = np.zeros(N_STATES)
        x[: self.nq] = np.asarray(qpos, dtype=np.float64)
        return x

    def step(self, x: npt.ArrayLike, v: npt.ArrayLike, i: int) -> FloatArray:
        """``f[x(t), v(t)]`` of eq. (12) for period ``i``."""
        xs = np.asarray(x, dtype=np.float64)
        w = self._saturate(self._pd(xs, np.asarray(v, dtype=np.float64), i))
        ctrl = self.fes_torques(xs, w)
        _, z_next = self._activation(xs, w)
        s_next = self._mj_step(xs, ctrl, i)
        return np.concatenate([s_next, z_next, w])

    def output(self, x: FloatArray) -> FloatArray:
        """``h[x]``: the angles of b and e."""
        return np.asarray(self.C @ x)

    def simulate(self, x0: npt.ArrayLike, v: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """States (N, 16) and outputs (N, 2) for inputs ``v`` (N, 2) from ``x0``."""
        vs = np.asarray(v, dtype=np.float64)
        xs = np.zeros((vs.shape[0], N_STATES))
        x = np.asarray(x0, dtype=np.float64).copy()
        for i in range(vs.shape[0]):
            xs[i] = x
            x = self.step(x, vs[i], i)
        return xs, xs @ self.C.T

    def states_from_trial(
        self, qpos: npt.ArrayLike, qvel: npt.ArrayLike, activations: npt.ArrayLike
    ) -> FloatArray:
        """Model states along a recorded trial.

        Parameters
        ----------
        qpos, qvel : (N, 5) arrays
            Measured joint angles and rates in joint order a..e.
        activations : (N, 2) array
            Activations the controller commanded (the identified IRC of the
            applied pulse widths); the LAD states follow from them exactly.
        """
        q = np.asarray(qpos, dtype=np.float64)
        qd = np.asarray(qvel, dtype=np.float64)
        w = np.asarray(activations, dtype=np.float64)
        n = q.shape[0]
        xs = np.zeros((n, N_STATES))
        xs[:, self.qidx] = q
        xs[:, self.nq + self.didx] = qd
        xs[1:, 14:16] = w[:-1]  # the previous period's activations
        for k, lad in enumerate(self.lad):
            # z' = phi z + g_prev w_prev + g_now w, summed in that order; only the
            # 2 x 2 product is left in the loop (numpy's, as before: it rounds
            # differently from plain floats)
            by_prev = lad.g_prev[None, :] * xs[:, 14 + k, None]
            by_now = lad.g_now[None, :] * w[:, k, None]
            phi = lad.phi
            z = np.zeros(2)
            rows = xs[:, 10 + 2 * k : 12 + 2 * k]
            for i in range(n):
                rows[i] = z
                z = phi @ z + by_prev[i] + by_now[i]
        return xs

    # ------------------------------------------------------------------ eqs. (16)-(17)
    def _fm_along(
        self, q: FloatArray, qd: FloatArray, jb: npt.NDArray[np.intp], jd: npt.NDArray[np.intp]
    ) -> tuple[FloatArray, FloatArray]:
        """``F_m`` (n, 2) along a trial and its central differences (n, 2, 16) in the state.

        The same floats as :meth:`jacobians` sample by sample: an array
        :class:`~sim.muscle.ForceLengthVelocity` is evaluated on the whole
        trial at once (:meth:`~sim.muscle.ForceLengthVelocity.array`), any
        other callable sample by sample.
        """
        n = q.shape[0]
        fm = np.ones((n, 2))
        dfm_dx = np.zeros((n, 2, N_STATES))
        h = 1e-5
        for k, m in enumerate(self.muscles):
            f = m.force_length_velocity
            if f is None:
                continue
            s = float(self._sign[k])
            a, r = q[:, k], s * qd[:, k]
            if isinstance(f, ForceLengthVelocity):
                fm[:, k] = f.array(a, r)
                dfm_dx[:, k, jb[k]] = (f.array(a + h, r) - f.array(a - h, r)) / (2 * h)
                dfm_dx[:, k, jd[k]] = s * (f.array(a, r + h) - f.array(a, r - h)) / (2 * h)
                continue
            for i, (ai, ri) in enumerate(zip(a.tolist(), r.tolist(), strict=True)):
                fm[i, k] = f(ai, ri)
                dfm_dx[i, k, jb[k]] = (f(ai + h, ri) - f(ai - h, ri)) / (2 * h)
                dfm_dx[i, k, jd[k]] = s * (f(ai, ri + h) - f(ai, ri - h)) / (2 * h)
        return fm, dfm_dx

    def _transitions(self, s: FloatArray, ctrl: FloatArray) -> tuple[FloatArray, FloatArray]:
        """MuJoCo's transition over each period, ``ds' = A_s ds + B_s dctrl`` (ctrl held).

        Parameters
        ----------
        s : (n, nq + nv) array
            ``qpos`` and ``qvel`` at the start of each period.
        ctrl : (n, nu) array
            The actuator controls held over each period.

        Returns
        -------
        a_s : (n, nq + nv, nq + nv) array
        b_s : (n, nq + nv, 2) array
            Only the FES actuators' columns.

        Notes
        -----
        ``mjd_transitionFD`` at every sub-step of the period, with ``mj_step``
        between sub-steps, written straight into preallocated arrays; the
        sub-step Jacobians are chained after the loop, over the whole trial at
        once. The step after a period's last Jacobian is skipped: the next
        period starts from its recorded state. (That step also left the
        constraint solver's warm start for the next period; the results are the
        same without it, bit for bit, with the joint limits engaged too:
        ``tests/sim/test_linearize_equal.py``.)
        """
        n, ns = s.shape
        nq, nsub, nu = self.nq, self.nsub, self.model.nu
        model, d = self.model, self.data
        qpos, qvel, d_ctrl = d.qpos, d.qvel, d.ctrl
        a_j = np.empty((nsub, n, ns, ns))
        b_j = np.empty((nsub, n, ns, nu))
        transition, step = mujoco.mjd_transitionFD, mujoco.mj_step
        last = nsub - 1
        for i in range(n):
            qpos[:] = s[i, :nq]
            qvel[:] = s[i, nq:]
            d_ctrl[:] = ctrl[i]
            for sub in range(nsub):
                transition(model, d, 1e-6, False, a_j[sub, i], b_j[sub, i], None, None)
                if sub < last:
                    step(model, d)
        fes = self.fes_ids
        a_s = a_j[0]
        b_s = b_j[0][:, :, fes]
        for sub in range(1, nsub):
            a_s = np.matmul(a_j[sub], a_s)
            b_s = np.matmul(a_j[sub], b_s) + b_j[sub][:, :, fes]
        return a_s, b_s

    def jacobians(
        self, x: npt.ArrayLike, v: npt.ArrayLike, i: int
    ) -> tuple[FloatArray, FloatArray]:
        """``A = df/dx`` (16, 16) and ``B = df/dv`` (16, 2) at ``(x, v)`` in period ``i``."""
        xs = np.asarray(x, dtype=np.float64)
        vs = np.asarray(v, dtype=np.float64)
        nq, nv = self.nq, self.nv
        ns = nq + nv
        raw = self._pd(xs, vs, i)
        hi = np.array([m.max_activation for m in self.muscles])
        active = (raw > 0.0) & (raw < hi)
        w = np.clip(raw, 0.0, hi)
        peak = np.array([m.peak_torque_nm for m in self.muscles])
        # dw/dx, dw/dv (2, 16), (2, 2)
        dw_dx = np.zeros((2, N_STATES))
        dw_dv = np.zeros((2, 2))
        for k, j in enumerate((_B, _E)):
            if active[k]:
                g = self._sign[k] / peak[k]
                dw_dx[k, self.qidx[j]] = -g * self.kp[k]
                dw_dx[k, nq + self.didx[j]] = -g * self.kd[k]
                dw_dv[k, k] = g * self.kp[k]
        # mean activation m and F_m, ctrl = P m F
        mean, _ = self._activation(xs, w)
        fm = self._fm(xs)
        dm_dx = np.zeros((2, N_STATES))
        dm_dw = np.zeros(2)
        for k, lad in enumerate(self.lad):
            dm_dx[k, 10 + 2 * k : 12 + 2 * k] = lad.c_z
            dm_dx[k, 14 + k] = lad.c_prev
            dm_dw[k] = lad.c_now
        dfm_dx = np.zeros((2, N_STATES))
        q, qd = self._joint(xs)
        for k, (m, j) in enumerate(zip(self.muscles, (_B, _E), strict=True)):
            if m.force_length_velocity is None:
                continue
            h = 1e-5
            f = m.force_length_velocity
            s = float(self._sign[k])
            dfm_dx[k, self.qidx[j]] = (
                f(float(q[k]) + h, s * float(qd[k])) - f(float(q[k]) - h, s * float(qd[k]))
            ) / (2 * h)
            dfm_dx[k, nq + self.didx[j]] = (
                s
                * (f(float(q[k]), s * float(qd[k]) + h) - f(float(q[k]), s * float(qd[k]) - h))
                / (2 * h)
            )
        inside = ((mean > 0.0) & (mean < 1.0)).astype(np.float64)
        mean_c = np.clip(mean, 0.0, 1.0)
        total_dm_dx = dm_dx + dm_dw[:, None] * dw_dx
        dctrl_dx = (peak * fm * inside)[:, None] * total_dm_dx + (peak * mean_c)[:, None] * dfm_dx
        dctrl_dv = (peak * fm * inside * dm_dw)[:, None] * dw_dv
        # MuJoCo transition over the period: ds' = As ds + Bs dctrl (ctrl held)
        d = self.data
        d.qpos[:] = xs[:nq]
        d.qvel[:] = xs[nq:ns]
        d.ctrl[self.fes_ids] = np.clip(peak * mean_c * fm, 0.0, None)
        d.ctrl[self.vol_ids] = self.drive[i]
        a_tot = np.eye(ns)
        b_tot = np.zeros((ns, self.model.nu))
        a_j = np.zeros((ns, ns))
        b_j = np.zeros((ns, self.model.nu))
        for _ in range(self.nsub):
            mujoco.mjd_transitionFD(self.model, d, 1e-6, False, a_j, b_j, None, None)
            a_tot = a_j @ a_tot
            b_tot = a_j @ b_tot + b_j
            mujoco.mj_step(self.model, d)
        b_fes = b_tot[:, self.fes_ids]
        a_full = np.zeros((N_STATES, N_STATES))
        b_full = np.zeros((N_STATES, 2))
        a_full[:ns, :ns] = a_tot
        a_full[:ns] += b_fes @ dctrl_dx
        b_full[:ns] = b_fes @ dctrl_dv
        for k, lad in enumerate(self.lad):
            rows = slice(10 + 2 * k, 12 + 2 * k)
            a_full[rows, 10 + 2 * k : 12 + 2 * k] += lad.phi
            a_full[rows, 14 + k] += lad.g_prev
            a_full[rows] += np.outer(lad.g_now, dw_dx[k])
            b_full[rows] = np.outer(lad.g_now, dw_dv[k])
        a_full[14:16] = dw_dx
        b_full[14:16] = dw_dv
        return a_full, b_full

    def linearize(self, xs: npt.ArrayLike, v: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The LTV matrices ``A(t)`` (N, 16, 16) and ``B(t)`` (N, 16, 2) of eq. (17) along ``xs``.

        The same as :meth:`jacobians` at every sample, with the controller and
        muscle parts vectorized over the trial; only MuJoCo's transition
        Jacobians are evaluated sample by sample. ``C`` is :attr:`C` and ``D``
        is zero (the input acts on the angles one period later).
        """
        x_arr = np.asarray(xs, dtype=np.float64)
        v_arr = np.asarray(v, dtype=np.float64)
        n = x_arr.shape[0]
        nq, nv = self.nq, self.nv
        ns = nq + nv
        peak = np.array([m.peak_torque_nm for m in self.muscles])
        hi = np.array([m.max_activation for m in self.muscles])
        jb = self.qidx[[_B, _E]]
        jd = nq + self.didx[[_B, _E]]
        q, qd = x_arr[:, jb], x_arr[:, jd]
        tau = self.kp * (v_arr - q) + self.kd * (self.qd_ref[:n][:, [_B, _E]] - qd)
        raw = self._sign * tau / peak
        active = ((raw > 0.0) & (raw < hi)).astype(np.float64)
        w = np.clip(raw, 0.0, hi)
        g = active * self._sign / peak  # (n, 2)
        dw_dx = np.zeros((n, 2, N_STATES))
        dw_dv = np.zeros((n, 2, 2))
        for k in range(2):
            dw_dx[:, k, jb[k]] = -g[:, k] * self.kp[k]
            dw_dx[:, k, jd[k]] = -g[:, k] * self.kd[k]
            dw_dv[:, k, k] = g[:, k] * self.kp[k]
        dm_dx = np.zeros((2, N_STATES))
        dm_dw = np.zeros(2)
        mean = np.zeros((n, 2))
        for k, lad in enumerate(self.lad):
            dm_dx[k, 10 + 2 * k : 12 + 2 * k] = lad.c_z
            dm_dx[k, 14 + k] = lad.c_prev
            dm_dw[k] = lad.c_now
            mean[:, k] = (
                x_arr[:, 10 + 2 * k : 12 + 2 * k] @ lad.c_z
                + lad.c_prev * x_arr[:, 14 + k]
                + lad.c_now * w[:, k]
            )
        fm, dfm_dx = self._fm_along(q, qd, jb, jd)
        inside = ((mean > 0.0) & (mean < 1.0)).astype(np.float64)
        mean_c = np.clip(mean, 0.0, 1.0)
        total_dm_dx = dm_dx[None] + dm_dw[None, :, None] * dw_dx
        dctrl_dx = (peak * fm * inside)[:, :, None] * total_dm_dx + (peak * mean_c)[
            :, :, None
        ] * dfm_dx
        dctrl_dv = (peak * fm * inside * dm_dw)[:, :, None] * dw_dv
        ctrl = np.repeat(self.data.ctrl[None], n, axis=0)  # any other actuator as it is
        ctrl[:, self.fes_ids] = np.clip(peak * mean_c * fm, 0.0, None)
        ctrl[:, self.vol_ids] = self.drive[:n]
        a_s, b_s = self._transitions(x_arr[:, :ns], ctrl)
        a_full = np.zeros((n, N_STATES, N_STATES))
        b_full = np.zeros((n, N_STATES, 2))
        a_full[:, :ns, :ns] = a_s
        a_full[:, :ns] += np.einsum("nsk,nkx->nsx", b_s, dctrl_dx)
        b_full[:, :ns] = np.einsum("nsk,nkv->nsv", b_s, dctrl_dv)
        for k, lad in enumerate(self.lad):
            rows = slice(10 + 2 * k, 12 + 2 * k)
            a_full[:, rows, 10 + 2 * k : 12 + 2 * k] += lad.phi
            a_full[:, rows, 14 + k] += lad.g_prev
            a_full[:, rows] += lad.g_now[None, :, None] * dw_dx[:, k][:, None, :]
            b_full[:, rows] = lad.g_now[None, :, None] * dw_dv[:, k][:, None, :]
        a_full[:, 14:16] = dw_dx
        b_full[:, 14:16] = dw_dv
        return a_full, b_full
