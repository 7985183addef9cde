"""Station ``planar_hybrid``: the five-bar robot with hybrid fuzzy control (paper 001).

Per control period (50 Hz) the station

1. reads the motor angles and speeds (encoders) and the wrist force from the
   F/T sensor between the clamp and link 4 (with sensor noise);
2. sets the desired tangential force: the load (``-load`` resists, ``+load``
   assists) in active mode; in the robot-alone and passive modes, where
   nothing pushes the clamp along the path, a guide force (spring-damper
   towards a target point moving at the guided speed, the "target velocity"
   of paper 001, Fig. 10) fed forward without the force loop;
3. runs the hybrid controller (:class:`sim.control.hybrid.HybridController`)
   and the safety checks (workspace, path deviation, speed, force, e-stop);
4. drives the subject's arm: nothing (robot alone), passive stiffness, damping
   and optional spasticity (passive), or a subject who moves along the path at
   a preferred speed with movement noise and pushes against or with the load
   (active), and advances the physics 20 ms.

A trial ends when the end point reaches the end of the path (active) or when
the guided target has arrived and held for 0.5 s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np
from scipy.linalg import expm, solve_discrete_lyapunov

from sim.control.hybrid import HybridController, HybridGains
from sim.identify_planar import (
    ArmFit,
    ExcursionRecording,
    FrictionFit,
    arm_truth,
    excursion_profile,
    fit_arm,
    fit_friction,
    relative_error_percent,
)
from sim.kinds import StationKind, quantities
from sim.paths import PlanarPath, planar_path
from sim.patient import ArmAnthropometrics, RecoveryState
from sim.plants.five_bar import (
    GEAR_RATIO,
    MAX_JOINT_TORQUE_NM,
    PLANE_Z,
    FiveBarParams,
    SubjectParams,
    build_five_bar,
    forward_kinematics,
    inverse_kinematics,
    set_pose,
)
from sim.population import RobotTruth, from_record
from sim.protocol import PlanarHybridProtocol
from sim.runner import run_batch as run_plan
from sim.safety import (
    MotionLimits,
    SafetyEvent,
    SafetyLimits,
    SafetySupervisor,
    check_motion,
)
from sim.samples import SampleBuffer
from sim.station import BaseStation, FloatArray, Tick, TrialPlan, TrialResult

__all__ = ["KIND", "MovementNoise", "PlanarHybridStation", "plan", "run_batch", "shoulder_position"]

CONTROL_PERIOD_S = 0.02
#: The subject's hand, like the paths, lies in this box (robot plane, m).
WORKSPACE_MARGIN_M = 0.10
#: Guide force in robot-alone and passive modes (*default*): N/m, N s/m, N.
GUIDE_STIFFNESS = 400.0
GUIDE_DAMPING = 40.0
GUIDE_LIMIT_N = 30.0
GUIDE_RAMP_S = 0.4
HOLD_S = 0.5
#: Active subject (*defaults*): speed-keeping gain N s/m, movement noise sd N,
#: correlation time of the neural drive's variability s.
SUBJECT_SPEED_GAIN = 100.0
SUBJECT_LATERAL_NOISE_N = 1.5
SUBJECT_TANGENTIAL_NOISE_N = 0.8
SUBJECT_NOISE_TIME_S = 0.15
#: The muscles turn that drive into force through their activation dynamics, a
#: critically damped double pole; cat muscle: 1.55-2.8 Hz (Baratta & Solomonow 1990,
#: docs/MODELS.md#linear-activation-dynamics), the middle taken here. Human force has
#: no step changes.
SUBJECT_ACTIVATION_HZ = 2.2
SUBJECT_SPEED_SD = 0.05
#: Spasticity: stretch-reflex gain at spasticity 1 (Nm s/rad), threshold (rad/s), delay (s).
SPASTIC_GAIN = 3.0
SPASTIC_THRESHOLD = 0.2
SPASTIC_DELAY_S = 0.1
FORCE_SENSOR_NOISE_N = 0.05
#: Trial-to-trial variation of the robot's joint friction (relative sd, *default*).
FRICTION_SD = 0.15
#: Identification excursion (*defaults*): out-and-back cycles along the path, s (a slow
#: one and a faster one, so the friction fit sees different speeds); longest arc length
#: along the path, m; amplitude (m) and frequency (Hz, a whole number of cycles) of the
#: oscillation across the path; joint-space PD gains, Nm/rad and Nm s/rad.
IDENTIFICATION_CYCLES_S = (8.0, 4.0)
IDENTIFICATION_S = sum(IDENTIFICATION_CYCLES_S)
IDENTIFICATION_REACH_M = 0.25
IDENTIFICATION_CROSS_M = 0.02
IDENTIFICATION_CROSS_HZ = 5.0 / 12.0
IDENTIFICATION_KP = 300.0
IDENTIFICATION_KD = 12.0
#: Entropy added to the session seeds for the identification test's own random stream.
IDENTIFICATION_SEED = 7919
#: A joint torque held at the limit this long raises a ``torque_saturated`` event, s.
SATURATION_EVENT_S = 0.5
SATURATED_NM = 0.999 * MAX_JOINT_TORQUE_NM


class MovementNoise:
    """The active subject's force variability: drive noise through muscle activation.

    The neural drive's variability is an Ornstein-Uhlenbeck process (correlation
    time ``drive_time_s``); the force it produces passes through the muscles'
    critically damped activation dynamics ``wn^2 / (s + wn)^2`` (``wn = 2 pi
    activation_hz``), discretized exactly over one control period. The output is
    scaled so its stationary standard deviation is ``sd`` (one column per
    channel).

    Parameters
    ----------
    sd : sequence of float
        Stationary standard deviation of each channel, N.
    period_s, drive_time_s, activation_hz : float
    """

    def __init__(
        self,
        sd: tuple[float, ...],
        period_s: float = CONTROL_PERIOD_S,
        drive_time_s: float = SUBJECT_NOISE_TIME_S,
        activation_hz: float = SUBJECT_ACTIVATION_HZ,
    ) -> None:
        if not (period_s > 0 and drive_time_s > 0 and activation_hz > 0):
            raise ValueError("period_s, drive_time_s and activation_hz must be > 0")
        if not all(v >= 0 for v in sd):
            raise ValueError(f"sd must be >= 0, got {sd!r}")
        wn = 2.0 * math.pi * activation_hz
        # [a, a'] driven by the drive d (held over the period): a'' = wn^2 (d - a) - 2 wn a'
        cont = np.zeros((3, 3))
        cont[0:2, 0:2] = [[0.0, 1.0], [-wn * wn, -2.0 * wn]]
        cont[1, 2] = wn * wn
        disc = expm(cont * period_s)
        phi = math.exp(-period_s / drive_time_s)
        a = np.zeros((3, 3))  # state [d, a, a']
        a[0, 0] = phi
        a[1:3, 1:3] = disc[0:2, 0:2]
        a[1:3, 0] = disc[0:2, 2]
        b = np.array([math.sqrt(1.0 - phi * phi), 0.0, 0.0])
        cov = solve_discrete_lyapunov(a, np.outer(b, b))
        self._coef = [float(v) for v in (*a[0:3, 0:3].ravel(), b[0])]
        self._gain = [v / math.sqrt(float(cov[1, 1])) for v in sd]
        self._x = [[0.0, 0.0, 0.0] for _ in sd]

    def reset(self) -> None:
        self._x = [[0.0, 0.0, 0.0] for _ in self._gain]

    def step(self, white: FloatArray) -> list[float]:
        """Advance one period with standard normal ``white`` (one per channel); force, N."""
        a00, _, _, a10, a11, a12, a20, a21, a22, b0 = self._coef
        out = []
        for k, x in enumerate(self._x):
            d, f, fd = x
            x[0] = a00 * d + b0 * float(white[k])
            x[1] = a10 * d + a11 * f + a12 * fd
            x[2] = a20 * d + a21 * f + a22 * fd
            out.append(self._gain[k] * x[1])
        return out


def shoulder_position(arm: ArmAnthropometrics, reach_fraction: float = 0.88) -> tuple[float, float]:
    """Where the subject's shoulder sits so every planned path is within reach.

    The shoulder is 15 cm to the right of the paths' start and as far back as
    puts the farthest path point at ``reach_fraction`` of the arm's length.
    """
    reach = reach_fraction * (arm.upper_arm_length_m + arm.forearm_length_m)
    far = np.concatenate(
        [planar_path(n, d, n_segments=200).points for n in _ALL for d in ("cw", "ccw")]
    )
    sx = 0.15
    lo, hi = -2.0, float(np.max(far[:, 1]))
    for _ in range(60):
        sy = 0.5 * (lo + hi)
        if float(np.max(np.hypot(far[:, 0] - sx, far[:, 1] - sy))) > reach:
            lo = sy
        else:
            hi = sy
    return sx, hi


_ALL = ("straight", "left_oblique", "right_oblique", "circle", "figure_eight")


def _schema() -> dict[str, tuple[str, str]]:
    return {
        "t": ("s", "time since trial start"),
        "x": ("m", "end point x (robot plane, from the encoders)"),
        "y": ("m", "end point y"),
        "path_x": ("m", "nearest point of the planned path, x"),
        "path_y": ("m", "nearest point of the planned path, y"),
        "target_x": ("m", "target point x (guided target, or the nearest path point)"),
        "target_y": ("m", "target point y"),
        "path_error_cm": ("cm", "distance of the end point from the path"),
        "progress_m": ("m", "arc length of the nearest path point"),
        "speed_m_s": ("m/s", "end-point speed"),
        "force_t_n": ("N", "measured force along the direction of travel (robot on hand)"),
        "force_n_n": ("N", "measured force normal to the path"),
        "force_desired_n": ("N", "desired tangential force (load or guide)"),
        "tau1_nm": ("Nm", "joint torque of motor 1 applied"),
        "tau2_nm": ("Nm", "joint torque of motor 2 applied"),
    }


def trial_label(protocol: PlanarHybridProtocol) -> str:
    """What each trial is: ``robot_alone``, ``passive``, ``resisted``, ``assisted``, ``active``."""
    if protocol.mode in ("robot_alone", "passive"):
        return protocol.mode
    return protocol.load_kind + "ed" if protocol.load_n else "active"


def plan(
    protocol: PlanarHybridProtocol, context: Mapping[str, Any] | None = None
) -> list[TrialPlan]:
    """Every trial runs the protocol's path in its mode."""
    task = f"{protocol.trajectory}_{protocol.direction}"
    return [TrialPlan(trial_label(protocol), "assisted", task)] * protocol.trials


class PlanarHybridStation(BaseStation):
    """The five-bar station of paper 001 with its hybrid fuzzy controller or PI.

    Parameters
    ----------
    protocol : PlanarHybridProtocol
    arm : ArmAnthropometrics
        The subject's arm (unused in robot-alone mode).
    seed : int
        Session seed, combined with ``protocol.seed``.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The plant (public so a viewer can read its geoms).
    path : PlanarPath
    controller : HybridController
    """

    kind = "planar_hybrid"
    control_period_s = CONTROL_PERIOD_S
    error_unit = "cm"
    sample_schema = _schema()
    #: robot-alone and passive trials feed the guide force forward with the force loop
    #: off; True closes the force loop on it as in active trials (a fidelity switch,
    #: sim.fidelity.cohort measures the departure on and off)
    guide_force_loop: bool = False
    #: the active subject finds their own nearest path point on their hand (what a person
    #: sees); True hands them the controller's encoder-based index and its previous
    #: period's tangent instead (the earlier, hidden departure of issue 15)
    subject_reads_controller_index: bool = False

    def __init__(
        self,
        protocol: PlanarHybridProtocol,
        arm: ArmAnthropometrics,
        seed: int = 0,
        *,
        gains: HybridGains | None = None,
        context: Mapping[str, Any] | None = None,
    ) -> None:
        if not seed >= 0:
            raise ValueError(f"seed must be >= 0, got {seed!r}")
        context = context or {}
        self.protocol = protocol
        self.arm = arm
        self.robot = FiveBarParams()
        self.with_arm = protocol.mode != "robot_alone"
        self.shoulder = shoulder_position(arm)
        #: the population patient (sim.population) the context names, else None: then the
        #: subject's arm is the default SubjectParams and the robot the nominal one
        self.virtual_patient = from_record(context.get("virtual_patient"))
        draw = self.virtual_patient
        self.robot_truth = draw.robot if draw is not None else RobotTruth(friction_sd=FRICTION_SD)
        self._subject = (
            SubjectParams(stiffness=draw.elbow_tone_nm_per_rad)
            if draw is not None
            else SubjectParams()
        )
        #: the stretch reflex: a population patient's own, else the protocol's (legacy)
        self.spasticity = draw.spasticity if draw is not None else protocol.spasticity
        stored_recovery = context.get("recovery")
        if draw is not None:
            recovery = (
                RecoveryState.from_dict(stored_recovery).next_session()
                if stored_recovery
                else draw.recovery()
            )
            self.voluntary_capacity = recovery.capacity(draw.impairment)
            # paper 001's subjects move when asked (active mode) even in the "no voluntary
            # help" preset: participation "none" is the FES stations' instruction
            effort = 1.0 if draw.participation_mode == "none" else draw.participation
            #: scales the active subject's speed keeping and push (capacity x participation)
            self.voluntary_drive = self.voluntary_capacity * effort
        else:
            recovery = RecoveryState()
            self.voluntary_capacity = 1.0
            self.voluntary_drive = 1.0
        #: the patient's recovery (sim.patient.RecoveryState), updated after every active
        #: trial of a population patient
        self.recovery = recovery
        self.model = build_five_bar(
            self.robot, arm if self.with_arm else None, self.shoulder, self._subject
        )
        self.data = mujoco.MjData(self.model)
        self.path: PlanarPath = planar_path(protocol.trajectory, protocol.direction)
        m = self.model
        self._q = (m.joint("theta1").qposadr[0], m.joint("theta2").qposadr[0])
        self._v = (m.joint("theta1").dofadr[0], m.joint("theta2").dofadr[0])
        self._motor_ids = np.array([m.actuator("motor1").id, m.actuator("motor2").id])
        self._force_adr = m.sensor("ft_force").adr[0]
        self._ft_site = m.site("ft_site").id
        if self.with_arm:
            self._arm_q = (m.joint("shoulder").qposadr[0], m.joint("elbow").qposadr[0])
            self._arm_v = (m.joint("shoulder").dofadr[0], m.joint("elbow").dofadr[0])
            self._arm_ids = np.array([m.actuator("arm_shoulder").id, m.actuator("arm_elbow").id])
        self._nstep = max(1, round(CONTROL_PERIOD_S / m.opt.timestep))
        self._delay = max(1, round(SPASTIC_DELAY_S / CONTROL_PERIOD_S))
        self._arm_v_hist: list[tuple[float, float]] = [(0.0, 0.0)] * self._delay
        self._seeds = (int(seed), int(protocol.seed))
        self._events: list[SafetyEvent] = []
        self._saturation_event_periods = max(1, round(SATURATION_EVENT_S / CONTROL_PERIOD_S))

        # ---- what the controller knows: the session's own identification excursion
        given = (context.get("identification_recordings") or {}).get("excursion")
        #: the excursion the friction and arm models were fitted to (replayable:
        #: :meth:`identification_data`)
        self.identification_recording = (
            ExcursionRecording.from_dict(given) if given else self.record_identification()
        )
        self.friction_fit: FrictionFit | None = fit_friction(self.identification_recording)
        self.arm_fit: ArmFit | None = fit_arm(self.identification_recording)
        base_gains = gains if gains is not None else HybridGains()
        if self.friction_fit is not None:
            base_gains = replace(
                base_gains,
                friction_b_f=self.friction_fit.b_f,
                friction_tau_c=self.friction_fit.tau_c,
            )
        else:
            self._events.append(
                SafetyEvent(
                    "identification_failure",
                    "friction: too little motion in the identification excursion; "
                    "nominal friction compensation used",
                    0.0,
                )
            )
        if self.with_arm and self.arm_fit is None:
            self._events.append(
                SafetyEvent("identification_failure", "arm: no end-point model fitted", 0.0)
            )
        self.controller = HybridController(self.path, self.robot, protocol.controller, base_gains)
        lo = self.path.points.min(axis=0) - WORKSPACE_MARGIN_M
        hi = self.path.points.max(axis=0) + WORKSPACE_MARGIN_M
        self.limits = MotionLimits(
            workspace_min_m=(float(lo[0]), float(lo[1])),
            workspace_max_m=(float(hi[0]), float(hi[1])),
            max_path_deviation_m=protocol.max_path_deviation_cm / 100.0,
            max_speed_m_s=protocol.max_speed_m_s,
            max_force_n=protocol.max_force_n,
        )
        super().__init__(
            protocol=protocol,
            supervisor=SafetySupervisor(
                SafetyLimits(max_joint_torque_nm=MAX_JOINT_TORQUE_NM, max_joint_speed_rad_s=5.0)
            ),
            plan=plan(protocol),
        )
        self.protocol: PlanarHybridProtocol = protocol
        self.identification_metrics = self._identification_metrics()
        speed = protocol.speed_m_s
        self._guided_s = self.path.length / speed + GUIDE_RAMP_S
        if protocol.mode == "active":
            self._max_s = 2.5 * self.path.length / speed + 3.0
        else:
            self._max_s = self._guided_s + HOLD_S
        self._n_max = math.ceil(self._max_s / CONTROL_PERIOD_S) + 1
        self._n = self._n_max
        self._samples = SampleBuffer(self.sample_schema, self._n_max)
        self._done = False
        self._target = self.path.start
        self._subject_index = 0
        self._saturated_periods = 0
        self._saturated_total = 0
        self._voluntary_n_s = 0.0
        self._robot_assist_n_s = 0.0
        set_pose(m, self.data, self.path.start, self.robot, self.shoulder, self._arm_or_none)
        self._rng = np.random.default_rng(0)
        self._noise = MovementNoise((SUBJECT_LATERAL_NOISE_N, SUBJECT_TANGENTIAL_NOISE_N))
        self.pose_bodies = list(range(1, m.nbody))
        self.scene_items: list[object] = []

    @property
    def _arm_or_none(self) -> ArmAnthropometrics | None:
        return self.arm if self.with_arm else None

    # ---------------------------------------------------------- identification
    def _set_friction(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        """Draw the robot's true joint friction for one trial (temperature, lubrication).

        Each motor joint gets the nominal ``b_f``, ``tau_c`` times the patient's
        robot scale times its own drift ``max(0.5, 1 + friction_sd N(0, 1))``.
        Returns the viscous and Coulomb friction of both joints, ``(b1, b2, c1, c2)``.
        """
        truth = self.robot_truth
        for adr in self._v:
            drift = max(0.5, 1.0 + truth.friction_sd * float(rng.standard_normal()))
            scale = truth.friction_scale * drift
            self.model.dof_damping[adr] = self.robot.b_f * scale
            self.model.dof_frictionloss[adr] = self.robot.tau_c * scale
        b = [float(self.model.dof_damping[a]) for a in self._v]
        c = [float(self.model.dof_frictionloss[a]) for a in self._v]
        return b[0], b[1], c[0], c[1]

    def record_identification(self) -> ExcursionRecording:
        """The identification excursion on the plant (robot and the relaxed arm), recorded.

        The end point is driven on a joint-space PD (:data:`IDENTIFICATION_KP`,
        :data:`IDENTIFICATION_KD`, torques clipped at the joint limit) along the
        path to at most :data:`IDENTIFICATION_REACH_M` and back with a cosine
        speed profile over :data:`IDENTIFICATION_S`, with a
        :data:`IDENTIFICATION_CROSS_M` oscillation across the path; no force
        loop, no friction compensation. The friction drifts for the test as for
        a trial; the arm has its tone, damping and stretch reflex and does not
        help. Recorded: encoder angles, joint speeds, joint torques, the F/T
        force (with its noise) and the end point.
        """
        rng = np.random.default_rng(np.random.SeedSequence([*self._seeds, IDENTIFICATION_SEED]))
        self._set_friction(rng)
        model, d, path = self.model, self.data, self.path
        set_pose(model, d, path.start, self.robot, self.shoulder, self._arm_or_none)
        n = round(IDENTIFICATION_S / CONTROL_PERIOD_S) + 1
        t = np.arange(n, dtype=np.float64) * CONTROL_PERIOD_S
        u = excursion_profile(t, IDENTIFICATION_CYCLES_S)
        reach = min(path.length, IDENTIFICATION_REACH_M)
        cross = IDENTIFICATION_CROSS_M * np.sin(2.0 * math.pi * IDENTIFICATION_CROSS_HZ * t)
        q_ref = np.empty((n, 2))
        hint = 0
        for i in range(n):
            near = path.nearest(path.point_at(float(u[i]) * reach), hint)
            hint = near.index
            q_ref[i] = inverse_kinematics(near.point + cross[i] * near.normal, self.robot)
        dq_ref = np.asarray(np.gradient(q_ref, CONTROL_PERIOD_S, axis=0), dtype=np.float64)
        enc = self.robot_truth.quantize
        rec = {k: np.empty((n, 2)) for k in ("theta", "dtheta", "tau", "force", "end_point")}
        self._arm_v_hist = [(0.0, 0.0)] * self._delay
        limit = MAX_JOINT_TORQUE_NM
        for i in range(n):
            th = (enc(float(d.qpos[self._q[0]])), enc(float(d.qpos[self._q[1]])))
            dth = (float(d.qvel[self._v[0]]), float(d.qvel[self._v[1]]))
            fx, fy = self._wrist_force(rng)
            kp, kd = IDENTIFICATION_KP, IDENTIFICATION_KD
            tau = [kp * (q_ref[i, k] - th[k]) + kd * (dq_ref[i, k] - dth[k]) for k in range(2)]
            tau = [min(max(v, -limit), limit) for v in tau]
            rec["theta"][i] = th
            rec["dtheta"][i] = dth
            rec["tau"][i] = tau
            rec["force"][i] = (fx, fy)
            rec["end_point"][i] = forward_kinematics(th[0], th[1], self.robot)
            d.ctrl[self._motor_ids[0]] = tau[0] / GEAR_RATIO
            d.ctrl[self._motor_ids[1]] = tau[1] / GEAR_RATIO
            if self.with_arm:
                self._passive_arm_torques()
            mujoco.mj_step(model, d, nstep=self._nstep)
        d.ctrl[:] = 0.0
        set_pose(model, d, path.start, self.robot, self.shoulder, self._arm_or_none)
        return ExcursionRecording(
            dt=CONTROL_PERIOD_S,
            l1=self.robot.l1,
            l4=self.robot.l4,
            with_arm=self.with_arm,
            **rec,
        )

    def _wrist_force(self, rng: np.random.Generator) -> tuple[float, float]:
        """The F/T sensor's force, robot on hand, in the robot plane, with its noise, N."""
        d = self.data
        raw0, raw1, raw2 = d.sensordata[self._force_adr : self._force_adr + 3].tolist()
        rot0, rot1, rot2, rot3, rot4, rot5 = d.site_xmat[self._ft_site][:6].tolist()
        noise = rng.standard_normal(2)
        fx = rot0 * raw0 + rot1 * raw1 + rot2 * raw2 + FORCE_SENSOR_NOISE_N * float(noise[0])
        fy = rot3 * raw0 + rot4 * raw1 + rot5 * raw2 + FORCE_SENSOR_NOISE_N * float(noise[1])
        return fx, fy

    def _identification_metrics(self) -> dict[str, float]:
        """Fit quality and error against the hidden truth (every trial's metrics).

        Friction: relative error (Euclidean over the two joints) of the joints'
        ``b_f`` and ``tau_c`` against the friction this station's robot had (or,
        for a replayed recording, would have had) during its test. Arm: Frobenius relative
        error of the end-point stiffness and damping against the true arm
        linearised at the fit's centre (:func:`sim.identify_planar.arm_truth`).
        """
        metrics: dict[str, float] = {}
        fit = self.friction_fit
        b1, b2, c1, c2 = self._test_friction()
        metrics["id_vaf_friction_percent"] = fit.vaf_percent if fit is not None else 0.0
        if fit is not None:
            metrics["id_friction_viscous_error_percent"] = relative_error_percent(
                fit.joint_b_f, (b1, b2)
            )
            metrics["id_friction_coulomb_error_percent"] = relative_error_percent(
                fit.joint_tau_c, (c1, c2)
            )
        if self.with_arm:
            arm = self.arm_fit
            metrics["id_vaf_arm_percent"] = arm.vaf_percent if arm is not None else 0.0
            if arm is not None:
                k_true, d_true = arm_truth(
                    arm.center,
                    self.shoulder,
                    self.arm.upper_arm_length_m,
                    self.arm.forearm_length_m,
                    self._subject.stiffness,
                    self._subject.damping,
                    self._subject.rest_angles,
                )
                metrics["id_arm_stiffness_error_percent"] = relative_error_percent(
                    arm.stiffness, k_true
                )
                metrics["id_arm_damping_error_percent"] = relative_error_percent(
                    arm.damping, d_true
                )
        metrics["id_failed"] = float(any(e.cause == "identification_failure" for e in self._events))
        return metrics

    def _test_friction(self) -> tuple[float, float, float, float]:
        """This station's true friction during its identification test (not run: drawn alike)."""
        saved = (self.model.dof_damping.copy(), self.model.dof_frictionloss.copy())
        rng = np.random.default_rng(np.random.SeedSequence([*self._seeds, IDENTIFICATION_SEED]))
        out = self._set_friction(rng)
        self.model.dof_damping[:], self.model.dof_frictionloss[:] = saved
        return out

    def identification_data(self) -> dict[str, dict[str, Any]]:
        """This session's identification test, JSON-able (``{"excursion": ...}``).

        Given back as ``context["identification_recordings"]`` (the key
        ``exo3d_fes`` reads too), it rebuilds the same controller on any patient.
        """
        return {"excursion": self.identification_recording.as_dict()}

    @property
    def identified_models(self) -> dict[str, Any]:
        """The friction and arm models the controller was given (JSON-able)."""
        return {
            "friction": self.friction_fit.as_dict() if self.friction_fit is not None else None,
            "arm": self.arm_fit.as_dict() if self.arm_fit is not None else None,
        }

    @property
    def recovery_state(self) -> dict[str, Any] | None:
        """A population patient's :class:`~sim.patient.RecoveryState` now (None otherwise)."""
        return self.recovery.as_dict() if self.virtual_patient is not None else None

    # ------------------------------------------------------------------ trials
    def _begin(self, plan: TrialPlan) -> None:
        index = self._index
        set_pose(
            self.model, self.data, self.path.start, self.robot, self.shoulder, self._arm_or_none
        )
        self.controller.reset()
        self._rng = np.random.default_rng(np.random.SeedSequence([*self._seeds, int(index)]))
        # the robot's friction drifts from trial to trial (temperature, lubrication)
        self._set_friction(self._rng)
        self._pref_speed = self.protocol.speed_m_s * (
            1.0 + SUBJECT_SPEED_SD * float(self._rng.standard_normal())
        )
        self._noise.reset()
        self._arm_v_hist = [(0.0, 0.0)] * self._delay
        self._samples.start(self._n_max)
        self._done = False
        self._target = self.path.start
        self._subject_index = 0
        self._saturated_periods = 0
        self._saturated_total = 0
        self._voluntary_n_s = 0.0
        self._robot_assist_n_s = 0.0

    def _trial_over(self) -> bool:
        return self._done or self._i >= self._n_max

    @property
    def trial_duration_s(self) -> float:
        if self.protocol.mode == "active":
            return float(self.path.length / self.protocol.speed_m_s + 1.0)
        return float(self._guided_s + HOLD_S)

    def _guide(self, t: float) -> tuple[float, float]:
        """Guided target arc length and speed at ``t`` (ramped trapezoid), m and m/s."""
        v = self.protocol.speed_m_s
        length = self.path.length
        ramp = GUIDE_RAMP_S
        if t <= ramp:
            s, sd = 0.5 * v * t * t / ramp, v * t / ramp
        else:
            s, sd = 0.5 * v * ramp + v * (t - ramp), v
        if s >= length - 0.5 * v * ramp:  # symmetric ramp down at the end
            tail = max(0.0, self._guided_s - t)
            s, sd = length - 0.5 * v * tail * tail / ramp, v * tail / ramp
        return min(s, length), max(sd, 0.0)

    def _tick(self) -> Tick:
        i = self._i
        t = i * CONTROL_PERIOD_S
        d = self.data
        rng = self._rng
        enc = self.robot_truth.quantize
        th = (enc(float(d.qpos[self._q[0]])), enc(float(d.qpos[self._q[1]])))
        dth = (float(d.qvel[self._v[0]]), float(d.qvel[self._v[1]]))
        # plain floats (the same IEEE products as numpy's scalars, without their cost)
        raw0, raw1, raw2 = d.sensordata[self._force_adr : self._force_adr + 3].tolist()
        rot0, rot1, rot2, rot3, rot4, rot5 = d.site_xmat[self._ft_site][:6].tolist()
        fx = rot0 * raw0 + rot1 * raw1 + rot2 * raw2
        fy = rot3 * raw0 + rot4 * raw1 + rot5 * raw2
        noise = rng.standard_normal(4)
        fx += FORCE_SENSOR_NOISE_N * float(noise[0])
        fy += FORCE_SENSOR_NOISE_N * float(noise[1])
        r = self.robot
        x = r.l1 * math.cos(th[0]) - r.l4 * math.cos(th[1])
        y = r.l1 * math.sin(th[0]) - r.l4 * math.sin(th[1])
        vx = -r.l1 * math.sin(th[0]) * dth[0] + r.l4 * math.sin(th[1]) * dth[1]
        vy = r.l1 * math.cos(th[0]) * dth[0] - r.l4 * math.cos(th[1]) * dth[1]
        speed = math.hypot(vx, vy)

        mode = self.protocol.mode
        path = self.path
        tangent = path.tangents[self.controller.index]
        v_t = vx * tangent[0] + vy * tangent[1]
        if mode == "active":
            load = self.protocol.load_n
            desired = -load if self.protocol.load_kind == "resist" else load
            force_loop = True
        else:
            s_ref, v_ref = self._guide(t)
            s_now = path.arc_length(self.controller.index)
            desired = GUIDE_STIFFNESS * (s_ref - s_now) + GUIDE_DAMPING * (v_ref - v_t)
            desired = min(max(desired, -GUIDE_LIMIT_N), GUIDE_LIMIT_N)
            force_loop = self.guide_force_loop
            self._target = path.point_at(s_ref)
        out = self.controller.step(th, dth, (fx, fy), desired, force_loop=force_loop)
        near_pt = path.points[out.index]
        if mode == "active":
            self._target = near_pt

        trip = check_motion(
            self.limits,
            position=(x, y),
            path_deviation_m=out.lateral_m,
            speed_m_s=speed,
            force_n=math.hypot(fx, fy),
        )
        with self._lock:
            if trip is not None:
                self.supervisor.trip(trip[0], trip[1], t)
            wanted = {"tau1_nm": float(out.tau[0]), "tau2_nm": float(out.tau[1])}
            commands, events = self.supervisor.filter(wanted, t=t, joint_speeds=dth)
            if self.supervisor.latched:
                self._tripped = True
            d.ctrl[self._motor_ids[0]] = commands["tau1_nm"] / GEAR_RATIO
            d.ctrl[self._motor_ids[1]] = commands["tau2_nm"] / GEAR_RATIO
        if self._events:  # construction events (identification failure), with the first tick
            events = [*self._events, *events]
            self._events = []
        if max(abs(commands["tau1_nm"]), abs(commands["tau2_nm"])) >= SATURATED_NM:
            self._saturated_periods += 1
            self._saturated_total += 1
            if self._saturated_periods == self._saturation_event_periods:
                events.append(
                    SafetyEvent(
                        "torque_saturated",
                        f"a joint torque at the {MAX_JOINT_TORQUE_NM:.0f} Nm limit for "
                        f"{SATURATION_EVENT_S:.1f} s",
                        t,
                    )
                )
        else:
            self._saturated_periods = 0
        if self.with_arm:
            if mode == "active":
                self._robot_assist_n_s += max(0.0, out.force_t_n) * CONTROL_PERIOD_S
                if self.subject_reads_controller_index:
                    self._drive_arm(out.index, v_t, noise)
                else:
                    self._drive_arm(*self._subject_view(dth), noise)
            else:
                self._drive_arm(out.index, v_t, noise)

        err_cm = 100.0 * abs(out.lateral_m)
        target = self._target
        # one row in sample_schema order
        self._samples.row(
            i,
            (
                t,
                x,
                y,
                near_pt[0],
                near_pt[1],
                target[0],
                target[1],
                err_cm,
                path.arc_length(out.index),
                speed,
                out.force_t_n,
                out.force_n_n,
                desired,
                commands["tau1_nm"],
                commands["tau2_nm"],
            ),
        )

        mujoco.mj_step(self.model, d, nstep=self._nstep)
        self._i += 1
        if mode == "active":
            self._done = out.index >= path.points.shape[0] - 3 and (not path.closed or t > 1.0)
        else:
            self._done = t >= self._guided_s + HOLD_S
        # the filter's dict and list are new on every call: no copies. The telemetry
        # frame is built only when someone reads it (a live session, not a batch)
        return Tick(
            t,
            "move",
            err_cm,
            commands,
            events,
            frame=lambda: {
                "force_t_n": out.force_t_n,
                "force_n_n": out.force_n_n,
                "force_desired_n": desired,
                "speed_cm_s": 100.0 * speed,
                "x_cm": 100.0 * x,
                "y_cm": 100.0 * y,
                "target_x_cm": 100.0 * float(target[0]),
                "target_y_cm": 100.0 * float(target[1]),
            },
        )

    def _subject_view(self, dth: tuple[float, float]) -> tuple[int, float]:
        """What the subject sees: their hand's nearest path point and speed along the path.

        The subject's own nearest-point search on the true hand position (the
        clamp holds the wrist), not the controller's encoder-based index.
        """
        d = self.data
        r = self.robot
        th0, th1 = float(d.qpos[self._q[0]]), float(d.qpos[self._q[1]])
        hx = r.l1 * math.cos(th0) - r.l4 * math.cos(th1)
        hy = r.l1 * math.sin(th0) - r.l4 * math.sin(th1)
        near = self.path.nearest((hx, hy), self._subject_index)
        self._subject_index = near.index
        vx = -r.l1 * math.sin(th0) * dth[0] + r.l4 * math.sin(th1) * dth[1]
        vy = r.l1 * math.cos(th0) * dth[0] - r.l4 * math.cos(th1) * dth[1]
        tx, ty = float(near.tangent[0]), float(near.tangent[1])
        return near.index, vx * tx + vy * ty

    def _passive_arm_torques(self) -> tuple[float, float]:
        """The delayed stretch reflex of the arm's joints for this period, Nm (0 without)."""
        if self.spasticity <= 0.0:
            return 0.0, 0.0
        # velocity-dependent stretch reflex with a delay (Feng & Mak 2002;
        # docs/MODELS.md#spastic-reflex)
        d = self.data
        hist = self._arm_v_hist
        delayed = hist.pop(0)
        hist.append((float(d.qvel[self._arm_v[0]]), float(d.qvel[self._arm_v[1]])))
        gain = SPASTIC_GAIN * self.spasticity
        tau0 = -gain * math.copysign(max(0.0, abs(delayed[0]) - SPASTIC_THRESHOLD), delayed[0])
        tau1 = -gain * math.copysign(max(0.0, abs(delayed[1]) - SPASTIC_THRESHOLD), delayed[1])
        d.ctrl[self._arm_ids[0]] = tau0
        d.ctrl[self._arm_ids[1]] = tau1
        return tau0, tau1

    def _drive_arm(self, index: int, v_t: float, noise: FloatArray) -> None:
        """Voluntary torque and spasticity of the subject's arm for this period.

        The active subject's push (the expected load) and speed keeping are
        scaled by :attr:`voluntary_drive` (1 without a population patient).
        """
        d = self.data
        tau0, tau1 = self._passive_arm_torques()
        if self.protocol.mode == "active":
            a = float(d.qpos[self._arm_q[0]])
            e = float(d.qpos[self._arm_q[1]])
            lu, lf = self.arm.upper_arm_length_m, self.arm.forearm_length_m
            path = self.path
            s = path.arc_length(index)
            remaining = path.length - s
            v = self._pref_speed * min(1.0, 0.3 + s / 0.03, (remaining + 0.004) / 0.05)
            load = self.protocol.load_n
            expect = load if self.protocol.load_kind == "resist" else -load
            # movement noise on the lateral and tangential force (MovementNoise)
            lateral, along = self._noise.step(noise[2:4])
            # an active subject carries their own arm's passive spring
            rest = self._subject.rest_angles
            tau0 += self._subject.stiffness * (a - rest[0])
            tau1 += self._subject.stiffness * (e - rest[1])
            voluntary = expect + SUBJECT_SPEED_GAIN * (v - v_t)
            if self.voluntary_drive != 1.0:
                voluntary *= self.voluntary_drive
            self._voluntary_n_s += abs(voluntary) * CONTROL_PERIOD_S
            f_t = voluntary + along
            t_vec, n_vec = path.tangents[index], path.normals[index]
            fx = f_t * float(t_vec[0]) + lateral * float(n_vec[0])
            fy = f_t * float(t_vec[1]) + lateral * float(n_vec[1])
            s1, c1 = math.sin(a), math.cos(a)
            s12, c12 = math.sin(a + e), math.cos(a + e)
            tau0 += (-lu * s1 - lf * s12) * fx + (lu * c1 + lf * c12) * fy
            tau1 += (-lf * s12) * fx + (lf * c12) * fy
        d.ctrl[self._arm_ids[0]] = tau0
        d.ctrl[self._arm_ids[1]] = tau1

    def voluntary_share(self) -> float:
        """The subject's share of the tangential force over the trial, 0-1.

        Their voluntary push and speed keeping (``|F_vol|`` summed) against the
        robot's force along the direction of travel when it assists; a resisted
        trial is all the subject's own work.
        """
        vol, robot = self._voluntary_n_s, self._robot_assist_n_s
        return float(min(1.0, max(0.0, vol / (vol + robot)))) if vol + robot > 0 else 0.0

    def _end(self, plan: TrialPlan) -> TrialResult:
        n = self._i
        cols = self._samples.columns(n)
        err = cols["path_error_cm"]
        rms = float(np.sqrt(np.mean(err**2))) if n else 0.0
        metrics = {
            "mean_path_error_cm": float(np.mean(err)) if n else 0.0,
            "max_path_error_cm": float(np.max(err)) if n else 0.0,
            "mean_speed_cm_s": 100.0 * float(np.mean(cols["speed_m_s"])) if n else 0.0,
            "max_normal_force_n": float(np.max(np.abs(cols["force_n_n"]))) if n else 0.0,
            "completed": 1.0 if self._done and not self._tripped else 0.0,
            "progress_fraction": float(cols["progress_m"][-1] / self.path.length) if n else 0.0,
        }
        if self.protocol.mode == "active" and n:
            late = cols["t"] >= 0.5
            f_err = np.abs(cols["force_t_n"] - cols["force_desired_n"])[late]
            if f_err.size:
                metrics["mean_tangential_force_error_n"] = float(np.mean(f_err))
                metrics["max_tangential_force_error_n"] = float(np.max(f_err))
                metrics["p95_tangential_force_error_n"] = float(np.percentile(f_err, 95))
                metrics["mean_tangential_force_n"] = float(np.mean(cols["force_t_n"][late]))
        metrics["torque_saturated_s"] = self._saturated_total * CONTROL_PERIOD_S
        metrics["voluntary_capacity"] = self.voluntary_capacity
        if self.protocol.mode == "active":
            share = self.voluntary_share()
            metrics["voluntary_share"] = share
            # practice: an active trial a population patient finished changes their recovery
            if self.virtual_patient is not None and not self._tripped:
                self.recovery = self.recovery.after_trial(share)
        metrics.update(self.identification_metrics)
        return TrialResult(
            index=self._index,
            rms_error=rms,
            joint_rms_error={"path": rms},
            metrics=metrics,
            samples=cols,
            duration_s=float(n * CONTROL_PERIOD_S),
        )

    def _after_abort(self) -> None:
        with self._lock:
            self.data.ctrl[:] = 0.0  # the subject's arm actuators too

    # ------------------------------------------------------------------ safety
    def applied_commands(self) -> dict[str, float]:
        ctrl = self.data.ctrl
        return {
            "tau1_nm": float(ctrl[self._motor_ids[0]]) * GEAR_RATIO,
            "tau2_nm": float(ctrl[self._motor_ids[1]]) * GEAR_RATIO,
        }

    def _zero_commands(self) -> None:
        self.data.ctrl[self._motor_ids] = 0.0

    # ------------------------------------------------------------------ viewer
    def reference_position(self) -> FloatArray:
        return np.array([self._target[0], self._target[1], PLANE_Z], dtype=np.float64)

    def _pose_at(self, data: Any, samples: Mapping[str, FloatArray], i: int) -> None:
        """The closed pose at the stored end point ``x``, ``y``."""
        point = (float(samples["x"][i]), float(samples["y"][i]))
        set_pose(self.model, data, point, self.robot, self.shoulder, self._arm_or_none)

    def end_point(self) -> FloatArray:
        """End point from the encoders, robot plane, m."""
        return forward_kinematics(
            float(self.data.qpos[self._q[0]]), float(self.data.qpos[self._q[1]]), self.robot
        )

    def add_scene_items(self, scene: Any) -> None:
        """Draw the planned path as a polyline (hook called by ``sim.viz.SceneStreamer``)."""
        pts = self.path.points[:: max(1, self.path.points.shape[0] // 200)]
        xyz = np.column_stack([pts, np.full(pts.shape[0], PLANE_Z)])
        segments = np.stack([xyz[:-1], xyz[1:]], axis=1).astype(np.float32)
        handle = scene.add_line_segments("/path", segments, (40, 90, 220), thickness=0.004)
        self.scene_items.append(handle)


def run_batch(
    protocol: PlanarHybridProtocol, arm: ArmAnthropometrics, seed: int = 0
) -> list[TrialResult]:
    """Run every trial of ``protocol`` as fast as possible."""
    return run_plan(PlanarHybridStation(protocol, arm, seed))


KIND = StationKind(
    name="planar_hybrid",
    title="Planar paths on a five-bar robot, hybrid fuzzy position/force control (paper 001)",
    protocol=PlanarHybridProtocol,
    factory=PlanarHybridStation,
    plan=plan,
    error_unit=PlanarHybridStation.error_unit,
    metrics=quantities(
        (
            "mean_path_error_cm",
            "cm",
            "Mean path error",
            "mean over every control period of the end point's distance from the planned path",
        ),
        ("max_path_error_cm", "cm", "Largest path error", "largest distance from the path"),
        ("mean_speed_cm_s", "cm/s", "Mean speed", "mean end-point speed over the trial"),
        ("max_normal_force_n", "N", "Largest normal force", "largest force across the path"),
        ("completed", "1", "Completed", "1 when the path was finished without a stop"),
        ("progress_fraction", "1", "Progress", "share of the path's length reached"),
        (
            "mean_tangential_force_error_n",
            "N",
            "Mean tangential force error",
            "active mode, after the first 0.5 s: mean |F_t - F_desired| (paper 001, Fig. 12)",
        ),
        (
            "max_tangential_force_error_n",
            "N",
            "Largest tangential force error",
            "active mode, after the first 0.5 s",
        ),
        (
            "p95_tangential_force_error_n",
            "N",
            "Tangential force error, 95th percentile",
            "active mode, after the first 0.5 s",
        ),
        (
            "mean_tangential_force_n",
            "N",
            "Mean tangential force",
            "active mode, after the first 0.5 s: the load the subject felt",
        ),
        (
            "torque_saturated_s",
            "s",
            "Time at the torque limit",
            "time a motor joint torque was at its 96 Nm limit",
        ),
        (
            "voluntary_capacity",
            "1",
            "Voluntary capacity",
            "the subject's capacity this session (impairment and recovery), 0-1",
        ),
        (
            "voluntary_share",
            "1",
            "Voluntary share",
            "active mode: the subject's share of the tangential force, 0-1",
        ),
        (
            "id_vaf_friction_percent",
            "%",
            "Friction fit VAF",
            "variance of the robot's own joint torque the friction fit accounts for (worse joint)",
        ),
        (
            "id_friction_viscous_error_percent",
            "%",
            "Viscous friction identification error",
            "identified against true viscous friction of both joints during the test, relative",
        ),
        (
            "id_friction_coulomb_error_percent",
            "%",
            "Coulomb friction identification error",
            "identified against true Coulomb friction of both joints during the test, relative",
        ),
        (
            "id_vaf_arm_percent",
            "%",
            "Arm fit VAF",
            "variance of the wrist force the linear arm model accounts for (worse axis)",
        ),
        (
            "id_arm_stiffness_error_percent",
            "%",
            "Arm stiffness identification error",
            "fitted end-point stiffness against the true arm's, linearised, relative",
        ),
        (
            "id_arm_damping_error_percent",
            "%",
            "Arm damping identification error",
            "fitted end-point damping against the true arm's, linearised, relative",
        ),
        (
            "id_failed",
            "1",
            "Identification failed",
            "1 when a fit could not be made (nominal friction kept)",
        ),
    ),
    commands=quantities(
        ("tau1_nm", "Nm", "Motor 1 torque"),
        ("tau2_nm", "Nm", "Motor 2 torque"),
    ),
    telemetry=quantities(
        ("force_t_n", "N", "Tangential force"),
        ("force_n_n", "N", "Normal force"),
        ("force_desired_n", "N", "Desired tangential force"),
        ("speed_cm_s", "cm/s", "Speed"),
        ("x_cm", "cm", "End point x"),
        ("y_cm", "cm", "End point y"),
        ("target_x_cm", "cm", "Target x"),
        ("target_y_cm", "cm", "Target y"),
    ),
    samples=PlanarHybridStation.sample_schema,
)
