"""Hybrid position/force control of the five-bar robot (paper 001, Sec. II-B/C, Fig. 2(b)).

At each 50 Hz period, with the path's nearest point, unit tangent ``t`` and
normal ``n`` (:meth:`sim.paths.PlanarPath.nearest`), the selection matrices
``S_T = t t^T`` and ``I - S_T = n n^T`` split the task:

* normal direction (position): the end-point error ``dX_N = (I - S_T)(x_d - x)``
  becomes an equivalent force ``dF_N = K_s dX_N`` (eq. 5) and a joint torque
  ``tau_N = J^T dF_N`` with the Jacobian of eq. (6). ``tau_N`` and its change
  per period are the fuzzy position controller's error and error change
  (Fig. 3, eq. 7), joint by joint; the error change is taken from the joint
  speeds (``HybridGains.position_change_from_speed``), not from differenced
  quantised encoder angles;
* tangential direction (force): the force error ``dF_T = S_T (F_d - F)`` gives
  ``tau_T = J^T dF_T``; a conventional PI (``K_P = 0.6``, ``K_I = 0.06``) with
  the fuzzy PI tuner (eq. 8) turns it into ``tau_F``; the desired force itself
  is fed forward through ``J^T`` (a departure from eq. (8), which is PI on the
  force error alone: ``HybridGains.force_feedforward`` False removes it);
* friction compensation adds eq. (4) with the nominal ``b_f``, ``tau_c`` (the
  Coulomb sign smoothed over a small speed band) for the joint speeds of the
  end point's motion along the path (see ``HybridGains.friction_along_path``);
  the viscous term on the joint speeds low-passed over 0.5 s
  (``HybridGains.friction_viscous_time_s``), so the joints keep their own damping
  at the force loop's oscillation frequencies.

The baseline (``controller="pi"``) replaces the fuzzy position controller by a
conventional PI on ``tau_N`` with the same gains as the force loop, and turns
the tuner off. ``controller="pid"`` adds a derivative term on ``tau_N``
(``HybridGains.kd_position``), the PI with damping of the fair-baseline
comparison (:mod:`sim.analysis.baselines`). Both baselines use
``HybridGains.k_s_baseline`` for ``K_s`` when it is set (> 0), else ``k_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from sim.control.fuzzy import FuzzyController, FuzzyPITuner, position_controller
from sim.paths import PlanarPath
from sim.plants.five_bar import MAX_JOINT_TORQUE_NM, FiveBarParams

__all__ = ["HybridController", "HybridGains", "HybridOutput"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class HybridGains:
    """Gains of the hybrid controller (*defaults* chosen for this plant at 50 Hz).

    ``K_s`` is not given in paper 001. It is shared by both controllers, but
    the fuzzy controller sees only the products ``position_error_scale x K_s``
    and ``position_change_scale x K_s`` (600 and 700 per m of lever arm), so
    ``K_s`` sets the PI baseline's stiffness alone. It is identified from the
    paper's passive PI result (Fig. 10: 1.014 +- 0.298 cm mean path error): with
    ``K_s`` 250 N/m the simulated passive PI error is 0.93 cm; values from about
    200 to 320 N/m fall within the published sd (175 trips the 3 cm path limit
    in 6 of 10 trials); the earlier 1000 N/m gave 0.22 cm, a baseline 4.5 times
    stiffer than the paper's. The robot-alone PI/fuzzy ratio is then a
    prediction, not a fit (``sim/fidelity/planar_hybrid.py``).

    Parameters
    ----------
    k_s : float
        Stiffness turning the normal position error into a force, N/m (eq. 5).
    position_error_scale, position_change_scale : float
        Scaling of ``tau_N`` (1/Nm) and of its change per period onto the fuzzy
        universe whose centres are -2..2.
    position_output_nm : float
        Joint torque per unit of the fuzzy output, Nm.
    kp, ki : float
        Conventional PI gains of the force loop (paper 001: 0.6, 0.06; ``ki``
        per period) and of the PI baseline's position loop.
    force_error_scale, force_change_scale : float
        Scaling of ``tau_T`` and its change for the fuzzy PI tuner.
    friction_b_f, friction_tau_c : float
        Nominal friction used for compensation, eq. (4).
    friction_speed_band : float
        Joint speed over which the Coulomb compensation ramps in, rad/s.
    k_s_baseline : float
        ``K_s`` of the PI / PID baselines when > 0 (0: ``k_s``), N/m; lets a
        baseline's stiffness be set by a stated rule without touching the
        fuzzy controller's inputs.
    kd_position : float
        Derivative gain of the PID baseline's position loop on ``tau_N``, s.
    friction_along_path : bool
        Compensate friction for the end point's motion along the planned path
        (the tangential part of the measured velocity, through ``J^-1``) rather
        than for the measured joint speeds. Near a joint's reversal the normal
        part (the position loop's small corrections) would flip the Coulomb term
        back and forth every period (chatter). False: eq. (4) on the encoders.
    force_feedforward : bool
        Feed the desired tangential force forward through ``J^T`` beside the PI
        on the force error (True, the default). Paper 001's eq. (8) is the PI on
        the force error alone: False is that form. With the force loop off
        (``step(force_loop=False)``) the feedforward is the only tangential
        command, so False leaves the tangential direction undriven there.
    position_change_from_speed : bool
        Take the change of ``tau_N`` per period (the fuzzy position controller's
        EC) from the measured joint speeds: ``J^T n (-K_s) (n . J theta') T``,
        the lateral error's rate (the distance to the nearest path point changes
        at the normal part of the end-point velocity) over one period. False:
        the difference of two successive ``tau_N``, which come from quantised
        encoder angles; with a 2048-count encoder one count moves the end point
        up to 1.4 mm, an EC of up to about 0.4 on the fuzzy universe every time
        the count flips (0.1-0.5 Nm per joint after the normal projection, at
        rest on the circle). The PID baseline's derivative keeps the
        difference (``tests/sim/test_baselines.py`` pins it).
    friction_viscous_share : float
        Share of ``friction_b_f`` compensated (0-1; default all of it).
    friction_viscous_time_s : float
        Time constant of the first-order low-pass on the joint speeds the
        viscous compensation uses, s (0: the speeds as measured). Compensating
        ``b_f`` times the measured speed cancels the joints' viscous damping
        along the path: the sampled force loop then has no damping left
        (linearly unstable at every contact stiffness) and the robot's Coulomb
        friction alone decides whether a contact oscillation grows, so the
        station's loop with its identified friction diverged on a contact spring
        at K_E 30 and 300 N/m but held at 100. On the low-passed speed the
        compensation still takes the friction of the steady motion away but
        leaves the damping at the loop's oscillation frequencies (0.5 s: a
        corner at 0.3 Hz): the PI loop holds from 30 to 450 N/m and diverges
        from 600, about the uncompensated loop's sampled limit (474 N/m
        predicted, 580 simulated, without Coulomb friction). A quarter of the measured
        speed instead (share 0.25, no filter) held up to 300 N/m but left three
        quarters of the friction to the subject (worst active force error
        1.27 N against 1.09 N) (``tests/sim/test_planar_hybrid_friction_loop.py``).
    """

    k_s: float = 250.0
    position_error_scale: float = 2.4
    position_change_scale: float = 2.8
    position_output_nm: float = 4.0
    kp: float = 0.6
    ki: float = 0.06
    force_error_scale: float = 1.0
    force_change_scale: float = 4.0
    friction_b_f: float = 0.5
    friction_tau_c: float = 0.8
    friction_speed_band: float = 0.005
    friction_along_path: bool = True
    force_feedforward: bool = True
    k_s_baseline: float = 0.0
    kd_position: float = 0.0
    position_change_from_speed: bool = True
    friction_viscous_share: float = 1.0
    friction_viscous_time_s: float = 0.5

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            values = value if isinstance(value, tuple) else (value,)
            if not all(v >= 0 for v in values):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        if not self.friction_viscous_share <= 1.0:
            raise ValueError(
                f"friction_viscous_share must be <= 1, got {self.friction_viscous_share!r}"
            )


@dataclass
class HybridOutput:
    """One period's torques and what the controller saw (for logging and metrics)."""

    tau: FloatArray  # (2,) joint torques, Nm
    index: int  # nearest path node
    lateral_m: float  # signed normal error of the end point, m
    force_t_n: float  # measured force along the tangent (robot on hand), N
    force_n_n: float  # measured force along the normal, N
    desired_t_n: float  # desired tangential force, N
    tangent: FloatArray = field(default_factory=lambda: np.zeros(2))


class HybridController:
    """The hybrid position/force controller of paper 001 (or its PI baseline).

    Parameters
    ----------
    path : PlanarPath
        The planned path (4000 arc-length segments).
    robot : FiveBarParams
        Link lengths for the Jacobian of eq. (6).
    controller : {"fuzzy", "pi", "pid"}
        Fuzzy position controller + fuzzy PI tuner, or conventional PI in both,
        or a PID position loop (PI force loop).
    gains : HybridGains, optional
    period_s : float
        Control period, s (paper 001: 50 Hz).
    """

    def __init__(
        self,
        path: PlanarPath,
        robot: FiveBarParams,
        controller: Literal["fuzzy", "pi", "pid"] = "fuzzy",
        gains: HybridGains | None = None,
        period_s: float = 0.02,
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self.period_s = float(period_s)
        if controller not in ("fuzzy", "pi", "pid"):
            raise ValueError(f"controller must be 'fuzzy', 'pi' or 'pid', got {controller!r}")
        self.path = path
        self.robot = robot
        self.controller = controller
        self.gains = gains if gains is not None else HybridGains()
        g = self.gains
        self._flc: FuzzyController = position_controller()
        fuzzy = controller == "fuzzy"
        self._tuners = [
            FuzzyPITuner(
                g.kp,
                g.ki,
                error_scale=g.force_error_scale,
                change_scale=g.force_change_scale,
                enabled=fuzzy,
            )
            for _ in range(2)
        ]
        self.reset()

    def reset(self, index: int = 0) -> None:
        """Clear the memories (integrals, previous errors) before a trial."""
        for tuner in self._tuners:
            tuner.reset()
        self._last_tau_n = [0.0, 0.0]
        self._pos_integral = [0.0, 0.0]
        self._slow_speeds = [0.0, 0.0]
        self.index = int(index)

    def step(
        self,
        theta: tuple[float, float],
        dtheta: tuple[float, float],
        force: tuple[float, float],
        desired_t_n: float,
        *,
        force_loop: bool = True,
    ) -> HybridOutput:
        """One control period.

        Parameters
        ----------
        theta, dtheta : (float, float)
            Motor joint angles (rad) and speeds (rad/s) from the encoders.
        force : (float, float)
            Force the robot applies on the wrist, robot plane, N (F/T sensor).
        desired_t_n : float
            Desired force along the direction of travel, N (negative resists).
        force_loop : bool
            False feeds the desired force forward without the PI/tuner loop
            (used when nothing holds the clamp, e.g. the robot alone); with
            ``gains.force_feedforward`` False nothing drives the tangent then.
        """
        r = self.robot
        g = self.gains
        th1, th2 = theta
        s1, c1 = math.sin(th1), math.cos(th1)
        s2, c2 = math.sin(th2), math.cos(th2)
        # end point and Jacobian of eq. (6) (sin(theta2 + pi) = -sin theta2)
        x = r.l1 * c1 - r.l4 * c2
        y = r.l1 * s1 - r.l4 * s2
        j11, j12, j21, j22 = -r.l1 * s1, r.l4 * s2, r.l1 * c1, -r.l4 * c2
        near = self.path.nearest((x, y), self.index)
        self.index = near.index
        tx, ty = float(near.tangent[0]), float(near.tangent[1])
        nx, ny = float(near.normal[0]), float(near.normal[1])

        # normal direction: eq. (5) then J^T
        k_s = g.k_s if self.controller == "fuzzy" or g.k_s_baseline <= 0 else g.k_s_baseline
        fn = -k_s * near.lateral  # dF_N = K_s dX_N along n
        tau_n = (j11 * nx * fn + j21 * ny * fn, j12 * nx * fn + j22 * ny * fn)
        if g.position_change_from_speed and self.controller == "fuzzy":
            # the lateral error's rate is n . J theta' (the nearest point's tangent is
            # normal to n); one period of it, through the same K_s and J^T n
            v_n = nx * (j11 * dtheta[0] + j12 * dtheta[1]) + ny * (
                j21 * dtheta[0] + j22 * dtheta[1]
            )
            dfn = -k_s * v_n * self.period_s
            changes = (j11 * nx * dfn + j21 * ny * dfn, j12 * nx * dfn + j22 * ny * dfn)
        else:
            changes = (tau_n[0] - self._last_tau_n[0], tau_n[1] - self._last_tau_n[1])
        tau_p = [0.0, 0.0]
        for k in range(2):
            change = changes[k]
            self._last_tau_n[k] = tau_n[k]
            if self.controller == "fuzzy":
                u = self._flc(g.position_error_scale * tau_n[k], g.position_change_scale * change)
                tau_p[k] = g.position_output_nm * u
            else:
                self._pos_integral[k] += g.ki * tau_n[k] * self.period_s
                tau_p[k] = g.kp * tau_n[k] + self._pos_integral[k]
                if self.controller == "pid":
                    tau_p[k] += g.kd_position * change / self.period_s

        # selection matrix I - S_T on the position controller's output: the
        # joint-wise fuzzy torques, seen at the end point (J^-T tau_P), keep only
        # their normal component, so they do not disturb the force loop
        det = j11 * j22 - j12 * j21
        if det != 0.0:
            fpx = (j22 * tau_p[0] - j21 * tau_p[1]) / det
            fpy = (-j12 * tau_p[0] + j11 * tau_p[1]) / det
            f_pn = fpx * nx + fpy * ny
            tau_p = [(j11 * nx + j21 * ny) * f_pn, (j12 * nx + j22 * ny) * f_pn]

        # tangential direction: feedforward (unless switched off) + PI (+ fuzzy tuner)
        # on the force error
        f_t = force[0] * tx + force[1] * ty
        f_n = force[0] * nx + force[1] * ny
        ff = desired_t_n if g.force_feedforward else 0.0
        ffx, ffy = ff * tx, ff * ty
        tau = [
            tau_p[0] + j11 * ffx + j21 * ffy,
            tau_p[1] + j12 * ffx + j22 * ffy,
        ]
        if force_loop:
            df = desired_t_n - f_t
            dfx, dfy = df * tx, df * ty
            tau_t = (j11 * dfx + j21 * dfy, j12 * dfx + j22 * dfy)
            for k in range(2):
                tau[k] += self._tuners[k].step(tau_t[k], self.period_s)

        # friction compensation, eq. (4), for the motion along the path
        speeds = self._friction_speeds(dtheta, (j11, j12, j21, j22), det, (tx, ty))
        band = max(g.friction_speed_band, 1e-9)
        for k in range(2):
            v = speeds[k]
            if g.friction_viscous_time_s > 0.0:
                a = self.period_s / (g.friction_viscous_time_s + self.period_s)
                self._slow_speeds[k] += a * (v - self._slow_speeds[k])
                tau[k] += g.friction_viscous_share * g.friction_b_f * self._slow_speeds[k]
            else:
                tau[k] += g.friction_viscous_share * g.friction_b_f * v
            tau[k] += g.friction_tau_c * math.tanh(v / band)
            tau[k] = min(max(tau[k], -MAX_JOINT_TORQUE_NM), MAX_JOINT_TORQUE_NM)
        return HybridOutput(
            tau=np.array(tau),
            index=near.index,
            lateral_m=near.lateral,
            force_t_n=f_t,
            force_n_n=f_n,
            desired_t_n=desired_t_n,
            tangent=near.tangent,
        )

    def _friction_speeds(
        self,
        dtheta: tuple[float, float],
        jac: tuple[float, float, float, float],
        det: float,
        tangent: tuple[float, float],
    ) -> tuple[float, float]:
        """Joint speeds for the friction compensation (see ``friction_along_path``)."""
        if not self.gains.friction_along_path or det == 0.0:
            return dtheta
        j11, j12, j21, j22 = jac
        tx, ty = tangent
        v_t = (j11 * dtheta[0] + j12 * dtheta[1]) * tx + (j21 * dtheta[0] + j22 * dtheta[1]) * ty
        wx, wy = v_t * tx, v_t * ty
        return ((j22 * wx - j12 * wy) / det, (-j21 * wx + j11 * wy) / det)
