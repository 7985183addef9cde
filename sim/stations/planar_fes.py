"""Station ``planar_fes``: planar reaching with FES of the triceps and ILC (paper 003, planar).

The controller learns from a patient it does not fully know. The plant is the
virtual patient's *true* triceps (:class:`~sim.patient.PlanarPatient`: IRC, LAD,
:math:`F_m`, fatigue, spastic reflex, voluntary effort) driving the planar arm of
:mod:`sim.plants.planar_arm`; the controllers use only the *identified* model.

Per control period (40 Hz, the stimulation pulse rate) in an assisted trial:

1. read the joint angles (encoder noise) and rates;
2. PD feedback (``K_p = 10``, ``K_d = 2``) on the elbow around the ILC-modified
   reference ``v_k`` gives the torque demand :math:`\\xi` (Fig. 4, serial
   arrangement: ILC acts on :math:`P = CG/(1 + CG)`);
3. the approximate linearizing controller, eq. (7), turns :math:`\\xi` into pulse
   width with the identified IRC inverse; :class:`~sim.safety.SafetySupervisor`
   clips it to the patient's maximum; the true muscle makes the torque;
4. the robot assists the shoulder only (impedance of eq. (6) towards the
   shoulder angle that puts the hand on the task line at the measured elbow
   flexion: :math:`\\hat x`, where the forearm line meets the path) and adds
   :math:`B_f, M_f` about the forearm; physics advances one period.

After each assisted trial the chosen law updates ``v``: phase-lead (9),
adjoint (10) or norm-optimal (S8)-(S10), or one of the baselines of
:mod:`sim.ilc_extra` (P-type ``v + L e``; robust norm-optimal, the norm-optimal
step times ``beta``), the model-based ones on the discrete closed loop
:func:`sim.control.linearizing.closed_loop_model` built from the identified
LAD. Every law goes through the same update (:meth:`PlanarFesStation._learn`):
assist-as-needed scaling of the step, the shift bound about the task's
reference, and the supervisor's pulse-width limit on the stimulation it asks
for. With ``assist_as_needed`` the gain is scaled by the observed error and the
feedforward fades towards the plain reference while the error is below target,
so stimulation falls as the patient's own effort rises.

Session plan (one :class:`~sim.station.TrialPlan` per trial, fixed at
construction and kept in the controller state): ``identification`` (isometric staircase test, arm
locked at 90 deg elbow) when needed; ``unassisted`` tracking of the four
standard tasks (no FES, no robot help); ``assisted`` trials in blocks over the
therapist's tasks; ``unassisted`` again.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from sim.control.linearizing import LinearizingController, closed_loop_model
from sim.control.pd import PDController
from sim.identify import fit_hammerstein, identification_error, settling_time_s, staircase
from sim.ilc import Adjoint, NormOptimal, PhaseLead
from sim.ilc_extra import PType, RobustNormOptimal
from sim.kinds import StationKind, quantities
from sim.muscle import ForceLengthVelocity, HammersteinMuscle, PassiveJoint
from sim.patient import ArmAnthropometrics, PlanarPatient, RecoveryState
from sim.plants.planar_arm import (
    ROBOT_B_F,
    ROBOT_B_U,
    ROBOT_K_U,
    ROBOT_M_F,
    TABLE_HEIGHT_M,
    PlanarArmKinematics,
    build_planar_arm,
    forearm_inertia,
    robot_links,
)
from sim.population import from_record
from sim.protocol import PlanarFesProtocol
from sim.runner import run_batch as run_plan
from sim.safety import SafetyLimits, SafetySupervisor
from sim.samples import SampleBuffer
from sim.station import (
    REFERENCE_PREFIX,
    BaseStation,
    FloatArray,
    SafetyEvent,
    Tick,
    TrialPlan,
    TrialResult,
    carried_input,
    warm_start_from_context,
)

__all__ = [
    "KIND",
    "NOMINAL_MUSCLE",
    "STANDARD_TASKS",
    "PlanarFesStation",
    "PlanarReference",
    "plan",
    "planar_reference",
    "run_batch",
]

CONTROL_PERIOD_S = 0.025
WAIT_S = 5.0
MOVEMENT_S = {"slow": 7.5, "fast": 5.0}
START_FRACTION, END_FRACTION = 0.55, 0.95
#: The four unassisted tracking tasks at the start and end of every session.
STANDARD_TASKS: tuple[tuple[int, str], ...] = (
    (20, "slow"),
    (20, "fast"),
    (40, "slow"),
    (40, "fast"),
)
IDENTIFICATION_S = 20.0
LOCK_ELBOW_RAD = math.pi / 2
#: Assumed model before any identification (defaults, docs/MODELS.md#muscle-model).
NOMINAL_MUSCLE = {
    "peak_torque_nm": 6.0,
    "threshold_us": 40.0,
    "saturation_us": 250.0,
    "natural_frequency_rad_s": 2.7,
    "delay_s": 0.02,
}
#: ILC may shift the elbow reference at most this far from the task's, rad.
MAX_REFERENCE_SHIFT_RAD = 0.8
TORQUE_SENSOR_NOISE_NM = 0.03
#: Voluntary shoulder tracking gains (the shoulder is less impaired), defaults.
SHOULDER_KV, SHOULDER_DV = 15.0, 2.0
#: Passive shoulder stiffness towards a rest angle (upper arm 50 deg from the x axis), defaults:
#: the only term that makes the 20 and 40 deg lines differ for the planar arm.
SHOULDER_PASSIVE_NM_PER_RAD, SHOULDER_REST_RAD = 2.0, 0.87
#: Fade of the feedforward per trial while the error is below target (assist as needed).
AAN_FADE = 0.2
#: The update laws ``PlanarFesProtocol.ilc_law`` selects.
IlcLaw = PhaseLead | Adjoint | NormOptimal | PType | RobustNormOptimal
_PHASES = ("wait", "move", "hold")


def task_key(angle_deg: int, speed: str) -> str:
    """The key of a planar task (and of its ILC memory): ``a20_slow``."""
    return f"a{int(angle_deg)}_{speed}"


def _trial(
    label: str, angle_deg: int = 20, speed: str = "slow", block: str = "assisted"
) -> TrialPlan:
    return TrialPlan(
        label, block, task_key(angle_deg, speed), {"angle_deg": int(angle_deg), "speed": speed}
    )


def _angle(plan: TrialPlan) -> int:
    return int(plan.params["angle_deg"])


def _speed(plan: TrialPlan) -> str:
    return str(plan.params["speed"])


@dataclass(frozen=True)
class PlanarReference:
    """Sampled reference of one task: the moving spot and the joint angles that reach it."""

    t: FloatArray  # (N,) s
    hand: FloatArray  # (N, 2) m, plane coordinates (shoulder at the origin)
    shoulder: FloatArray  # (N,) rad
    elbow: FloatArray  # (N,) rad, flexion
    shoulder_rate: FloatArray
    elbow_rate: FloatArray
    phase: FloatArray  # 0 wait, 1 move
    line: FloatArray  # (2, 2) start and end of the reference line

    @property
    def n(self) -> int:
        return int(self.t.shape[0])


def planar_reference(
    kin: PlanarArmKinematics, angle_deg: float, movement_s: float, dt: float = CONTROL_PERIOD_S
) -> PlanarReference:
    """Paper 003's planar task: wait 5 s, then extend from 55 % to 95 % of the arm length.

    The line leaves the shoulder at ``angle_deg`` from the y axis towards the
    midline; the spot moves along it with a minimum-jerk profile.
    """
    if not movement_s > 0 or not dt > 0:
        raise ValueError("movement_s and dt must be > 0")
    n = round((WAIT_S + movement_s) / dt)
    t = np.arange(n, dtype=np.float64) * dt
    a = math.radians(angle_deg)
    direction = np.array([-math.sin(a), math.cos(a)])
    r0, r1 = START_FRACTION * kin.length_m, END_FRACTION * kin.length_m
    s = np.clip((t - WAIT_S) / movement_s, 0.0, 1.0)
    shape = s**3 * (10 - 15 * s + 6 * s * s)
    r = r0 + (r1 - r0) * shape
    hand = r[:, None] * direction[None, :]
    shoulder, elbow = kin.inverse(hand)
    return PlanarReference(
        t=t,
        hand=hand,
        shoulder=shoulder,
        elbow=elbow,
        shoulder_rate=np.gradient(shoulder, dt),
        elbow_rate=np.gradient(elbow, dt),
        phase=(t >= WAIT_S).astype(np.float64),
        line=np.stack([r0 * direction, r1 * direction]),
    )


def _build_schema() -> dict[str, tuple[str, str]]:
    return {
        "t": ("s", "time since trial start"),
        "ref_x": ("m", "target spot x in the table plane (shoulder at 0)"),
        "ref_y": ("m", "target spot y in the table plane"),
        "hand_x": ("m", "hand centre x in the table plane"),
        "hand_y": ("m", "hand centre y in the table plane"),
        "shoulder_ref": ("rad", "shoulder angle reference"),
        "shoulder": ("rad", "measured shoulder angle (upper arm from the x axis)"),
        "elbow_ref": ("rad", "elbow flexion reference"),
        "elbow": ("rad", "measured elbow flexion"),
        "ilc_v": ("rad", "ILC-modified elbow reference of the feedback loop (v_k)"),
        "pw_triceps_us": ("us", "triceps pulse width applied"),
        "tau_fes_nm": ("Nm", "stimulated triceps torque (extension +)"),
        "tau_voluntary_nm": ("Nm", "patient's voluntary elbow torque (extension +)"),
        "tau_involuntary_nm": ("Nm", "passive and spastic elbow torque (extension +)"),
        "torque_measured_nm": ("Nm", "isometric elbow torque (identification trials)"),
        "fitness": ("1", "triceps fitness under fatigue (1 = fresh)"),
        "error_mm": ("mm", "distance from the hand to the target spot"),
        "ref_z": ("m", "target spot height (table plane), world frame; x, y as ref_x, ref_y"),
    }


def needs_identification(protocol: PlanarFesProtocol, context: Mapping[str, Any]) -> bool:
    """Identify first: ``always``, or ``auto`` without a stored model recent enough."""
    stored = context.get("muscle_model")
    recent = (
        stored is not None
        and float(stored.get("age_days", math.inf)) <= protocol.identification_max_age_days
    )
    return protocol.identification == "always" or (protocol.identification == "auto" and not recent)


def plan(protocol: PlanarFesProtocol, context: Mapping[str, Any] | None = None) -> list[TrialPlan]:
    """Identification when needed, unassisted tests, the assisted blocks, the tests again."""
    trials: list[TrialPlan] = []
    if needs_identification(protocol, context or {}):
        trials.append(_trial("identification", block="identification"))
    if protocol.unassisted_tracking:
        trials.extend(_trial("unassisted", a, s, "start") for a, s in STANDARD_TASKS)
    n_tasks = len(protocol.tasks)
    for j in range(protocol.trials):
        task = protocol.tasks[j * n_tasks // protocol.trials]
        trials.append(_trial("assisted", task.angle_deg, task.speed, "assisted"))
    if protocol.unassisted_tracking:
        trials.extend(_trial("unassisted", a, s, "end") for a, s in STANDARD_TASKS)
    return trials


_LABELS = ("identification", "unassisted", "assisted")
_BLOCKS = ("identification", "start", "assisted", "end")


class PlanarFesStation(BaseStation):
    """The planar FES + robot station with linearizing, PD and ILC control (paper 003).

    Parameters
    ----------
    protocol : PlanarFesProtocol
        Session parameters.
    arm : ArmAnthropometrics
        The patient's arm.
    seed : int
        Session seed, combined with ``protocol.seed`` for the virtual patient.
    context : dict, optional
        What the application knows about the patient: ``"muscle_model"``, the
        latest stored model ``{"params": {...}, "age_days": float}``, and
        ``"recovery"``, the stored :class:`~sim.patient.RecoveryState` dict.

    Attributes
    ----------
    identified_model : dict or None
        After an identification trial: ``{"muscle": "triceps", "params", "vaf_percent",
        "excitation", "n_samples", "trial_index"}`` for the application to store.
    """

    kind = "planar_fes"
    control_period_s = CONTROL_PERIOD_S
    error_unit = "mm"
    sample_schema = _build_schema()

    def __init__(
        self,
        protocol: PlanarFesProtocol,
        arm: ArmAnthropometrics,
        seed: int = 0,
        *,
        context: Mapping[str, Any] | None = None,
    ) -> None:
        if not seed >= 0:
            raise ValueError(f"seed must be >= 0, got {seed!r}")
        context = context or {}
        self.protocol = protocol
        self.arm = arm
        self.kin = PlanarArmKinematics(arm)
        self.model = build_planar_arm(arm)
        self.data = mujoco.MjData(self.model)
        self._nstep = max(1, round(CONTROL_PERIOD_S / self.model.opt.timestep))
        self._act = {n: self.model.actuator(n).id for n in ("robot_shoulder", "fes_triceps")}
        self._act_pe = self.model.actuator("patient_elbow").id
        self._act_ps = self.model.actuator("patient_shoulder").id
        self._mocap = [self.model.body(n).mocapid[0] for n in ("robot_link1", "robot_link2")]
        self._body_ids = [
            self.model.body(n).id
            for n in ("upper_arm", "forearm", "hand", "robot_link1", "robot_link2")
        ]
        entropy = np.random.SeedSequence([int(seed), int(protocol.seed)])
        #: the population patient (sim.population) the context names, else None (then the
        #: patient is the protocol's impairment and participation)
        self.virtual_patient = from_record(context.get("virtual_patient"))
        draw = self.virtual_patient
        if context.get("recovery"):
            recovery = RecoveryState.from_dict(context.get("recovery")).next_session()
        else:
            recovery = draw.recovery() if draw is not None else RecoveryState()
        if draw is None:
            self.patient = PlanarPatient(
                arm,
                protocol.impairment,
                int(entropy.generate_state(1)[0]),
                participation=protocol.participation,
                recovery=recovery,
            )
        else:
            draw = draw.session(recovery.sessions)
            truth = draw.muscles["triceps"]
            self.patient = PlanarPatient(
                arm,
                draw.impairment,
                int(entropy.generate_state(1)[0]),
                participation=draw.participation,
                recovery=recovery,
                triceps=truth.muscle(truth.force_length_velocity(ForceLengthVelocity())),
                spasticity=draw.spasticity,
                noise_torque_nm=draw.involuntary_noise_nm,
                # the planar arm's passive elbow: tone scaled from the exoskeleton's (defaults)
                elbow_tone_nm_per_rad=0.3 + 0.5 * draw.elbow_tone_nm_per_rad * draw.impairment,
            )
        stored = context.get("muscle_model")
        params = dict(stored["params"]) if stored is not None else dict(NOMINAL_MUSCLE)
        super().__init__(
            protocol=protocol,
            supervisor=SafetySupervisor(
                SafetyLimits(
                    max_pulse_width_us=protocol.max_pulse_width_us, max_joint_speed_rad_s=6.0
                )
            ),
            plan=plan(protocol, context),
        )
        self.protocol: PlanarFesProtocol = protocol
        self._identified_model: dict[str, Any] | None = None
        self.pd = PDController(protocol.kp, protocol.kd)
        self._set_model(params)
        self._refs: dict[tuple[int, str], PlanarReference] = {}
        self._v: dict[str, FloatArray] = {}
        #: per task, the elbow reference its ``_v`` was learned on (a later session's warm
        #: start checks that the task is still the same)
        self._v_reference: dict[str, FloatArray] = {}
        self._laws: dict[str, IlcLaw] = {}
        self._applied_pw = 0.0
        self._excitation = np.zeros(0)
        self._ref = self._reference(20, "slow")
        self._line_angle = math.pi / 2 + math.radians(20)
        self._n = self._ref.n
        self.pose_bodies = self._body_ids
        self._samples = SampleBuffer(self.sample_schema)
        self._trials_learned = 0
        self._last_trial_index = -1
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        mujoco.mj_forward(self.model, self.data)
        #: what the ILC starts from on each trained task: the learned input of the patient's
        #: earlier session (``context["ilc_memory"]``, protocol ``ilc_warm_start``) or
        #: nothing, and why
        self.warm_start_notes = warm_start_from_context(
            self, context, enabled=protocol.ilc_warm_start, tasks=self._trained_tasks()
        )

    # ----------------------------------------------------------------- setup
    @property
    def identified_model(self) -> dict[str, Any] | None:
        return self._identified_model

    @property
    def recovery_state(self) -> dict[str, Any]:
        """The patient's :class:`~sim.patient.RecoveryState` now, for the application to keep."""
        return self.patient.recovery.as_dict()

    def _set_model(self, params: dict[str, float]) -> None:
        """Controllers from the (identified) muscle model; ILC laws are rebuilt lazily."""
        self.muscle_params = {k: float(params[k]) for k in NOMINAL_MUSCLE}
        self.controller_muscle = HammersteinMuscle.from_params(self.muscle_params)
        self.linearizer = LinearizingController(
            self.controller_muscle, ForceLengthVelocity(), PassiveJoint()
        )
        self.nominal_plant = closed_loop_model(
            self.muscle_params["natural_frequency_rad_s"],
            forearm_inertia(self.arm) + ROBOT_M_F,
            ROBOT_B_F,
            self.pd,
            CONTROL_PERIOD_S,
        )
        self._laws = {}

    def _reference(self, angle_deg: int, speed: str) -> PlanarReference:
        key = (angle_deg, speed)
        if key not in self._refs:
            self._refs[key] = planar_reference(self.kin, angle_deg, MOVEMENT_S[speed])
        return self._refs[key]

    def _law(self, key: str, n: int) -> IlcLaw:
        """The protocol's law for task ``key`` (trials of ``n`` samples), built once per model."""
        law = self._laws.get(key)
        if law is None:
            p = self.protocol
            if p.ilc_law == "phase_lead":
                law = PhaseLead(p.ilc_gain, p.ilc_lead_samples)
            elif p.ilc_law == "p_type":
                law = PType(p.ilc_gain)
            elif p.ilc_law == "adjoint":
                law = Adjoint(self.nominal_plant, p.ilc_gain, n_samples=n)
            else:
                a, b, c, d = self.nominal_plant.at(0)
                if p.ilc_law == "robust_norm_optimal":
                    law = RobustNormOptimal(
                        a, b, c, d, p.norm_optimal_q, 1.0, beta=p.robust_beta, n_samples=n
                    )
                else:
                    law = NormOptimal(a, b, c, d, p.norm_optimal_q, 1.0, n_samples=n)
            self._laws[key] = law
        return law

    def _set_robot_assist(self, on: bool) -> None:
        aid = self._act["robot_shoulder"]
        k, b = (ROBOT_K_U, ROBOT_B_U) if on else (0.0, 0.0)
        self.model.actuator_gainprm[aid, 0] = k
        self.model.actuator_biasprm[aid, 1] = -k
        self.model.actuator_biasprm[aid, 2] = -b

    # ---------------------------------------------------------------- trials
    def _begin(self, plan: TrialPlan) -> None:
        index = self._index
        if self._last_trial_index >= 0 or index > 0:
            self.patient.triceps.rest(self.protocol.rest_s)
        self.patient.begin_trial(index)
        mujoco.mj_resetData(self.model, self.data)
        if plan.label == "identification":
            self._ref = self._reference(20, "slow")
            tau = settling_time_s(self.muscle_params["natural_frequency_rad_s"]) / 4.0
            self._excitation = staircase(
                IDENTIFICATION_S, CONTROL_PERIOD_S, tau, seed=self.patient.seed % (2**31)
            )
            self._n = self._excitation.shape[0]
            s0 = float(self._ref.shoulder[0])
            self.data.qpos[:] = [s0, LOCK_ELBOW_RAD]
        else:
            self._ref = self._reference(_angle(plan), _speed(plan))
            self._n = self._ref.n
            d = self._ref.line[1] - self._ref.line[0]
            self._line_angle = math.atan2(float(d[1]), float(d[0]))
            self.data.qpos[:] = [self._ref.shoulder[0], self._ref.elbow[0]]
            if plan.label == "assisted" and plan.task not in self._v:
                self._v[plan.task] = self._ref.elbow.copy()
                self._v_reference[plan.task] = self._ref.elbow.copy()
        self._set_robot_assist(plan.label == "assisted")
        self.data.ctrl[:] = 0.0
        self.data.ctrl[self._act["robot_shoulder"]] = self.data.qpos[0]
        mujoco.mj_forward(self.model, self.data)
        self._place_robot(self.data)
        self._samples.start(self._n)

    @property
    def _cols(self) -> dict[str, FloatArray]:
        """The trial's sample columns (views into the row buffer)."""
        return self._samples.views()

    def _place_robot(self, data: Any) -> None:
        """Put the robot's links (mocap bodies) where the hand in ``data`` holds them."""
        hand = np.array(self.kin.hand_xy(float(data.qpos[0]), float(data.qpos[1])))
        base, joint = robot_links(hand)
        z = TABLE_HEIGHT_M + 0.08
        for mid, (p0, p1) in zip(self._mocap, ((base, joint), (joint, hand)), strict=True):
            yaw = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
            data.mocap_pos[mid] = [p0[0], p0[1], z]
            data.mocap_quat[mid] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]

    def _filter(self, pw: float, t: float, speeds: FloatArray) -> tuple[float, list[SafetyEvent]]:
        commands, events = self.supervisor.filter({"pw_triceps_us": pw}, t=t, joint_speeds=speeds)
        return commands["pw_triceps_us"], events

    def _tick(self) -> Tick:
        if self._current.label == "identification":
            return self._tick_isometric()
        i = self._i
        ref = self._ref
        t = float(ref.t[i])
        plan = self._current
        q = self.data.qpos.copy()
        qd = self.data.qvel.copy()
        q_meas = self.patient.measure(q)
        elbow, elbow_rate = float(q_meas[1]), float(qd[1])
        v = vd = float(ref.elbow[i])
        pw_wanted = 0.0
        if plan.label == "assisted":
            v_arr = self._v[plan.task]
            v = float(v_arr[i])
            vd = float((v_arr[i] - v_arr[i - 1]) / CONTROL_PERIOD_S) if i > 0 else 0.0
            flexion_demand = self.pd(v, vd, elbow, elbow_rate)
            pw_wanted = self.linearizer.pulse_width(-flexion_demand, elbow, elbow_rate)
        with self._lock:
            pw, events = self._filter(pw_wanted, t, qd)
            if self.supervisor.latched:
                self._tripped = True
                pw = 0.0
                self.patient.triceps.reset()
                tau_fes = 0.0
            else:
                tau_fes = self.patient.triceps.step(
                    pw, CONTROL_PERIOD_S, angle_rad=float(q[1]), shortening_velocity_rad_s=-qd[1]
                )
            self.data.ctrl[self._act["fes_triceps"]] = tau_fes
            self._applied_pw = pw
        lag = round(PlanarPatient.REACTION_S / CONTROL_PERIOD_S)
        j = max(0, i - lag)
        tau_vol = self.patient.voluntary_torque(
            float(q[1]),
            float(qd[1]),
            float(ref.elbow[j]),
            float(ref.elbow_rate[j]),
            CONTROL_PERIOD_S,
        )
        tau_inv = self.patient.involuntary_torque(float(q[1]), float(qd[1]), CONTROL_PERIOD_S)
        shoulder_capacity = (1.0 - 0.5 * self.patient.impairment) * self.patient.participation
        tau_sh = shoulder_capacity * (
            SHOULDER_KV * (ref.shoulder[j] - q[0]) + SHOULDER_DV * (ref.shoulder_rate[j] - qd[0])
        ) - SHOULDER_PASSIVE_NM_PER_RAD * (q[0] - SHOULDER_REST_RAD)
        self.data.ctrl[self._act_pe] = tau_vol + tau_inv
        self.data.ctrl[self._act_ps] = max(-20.0, min(20.0, float(tau_sh)))
        # K_u (ctrl - q) - B_u q' with ctrl = ref + (B_u / K_u) ref': the impedance of eq. (6)
        # about the shoulder reference, damping relative to the reference's rate. The
        # reference puts the hand on the task line at the measured elbow flexion (x-hat of
        # eq. 6: the forearm line meets the path), so the robot corrects only across the line
        if plan.label == "assisted":
            sh_ref, sh_rate = self.kin.shoulder_on_line(elbow, float(qd[1]), self._line_angle)
            self.data.ctrl[self._act["robot_shoulder"]] = sh_ref + ROBOT_B_U / ROBOT_K_U * sh_rate
        else:
            self.data.ctrl[self._act["robot_shoulder"]] = ref.shoulder[i]

        hand = self.kin.hand_xy(float(q[0]), float(q[1]))
        err_mm = 1000.0 * math.hypot(hand[0] - ref.hand[i, 0], hand[1] - ref.hand[i, 1])
        fatigue = self.patient.triceps.fatigue
        # one row in sample_schema order (a single assignment keeps the tick cheap)
        self._samples.row(
            i,
            (
                t,
                ref.hand[i, 0],
                ref.hand[i, 1],
                hand[0],
                hand[1],
                ref.shoulder[i],
                q_meas[0],
                ref.elbow[i],
                elbow,
                v,
                pw,
                tau_fes,
                -tau_vol,
                -tau_inv,
                0.0,
                fatigue.fitness if fatigue is not None else 1.0,
                err_mm,
                TABLE_HEIGHT_M,
            ),
        )

        mujoco.mj_step(self.model, self.data, nstep=self._nstep)
        self._i += 1
        return Tick(t, _PHASES[int(ref.phase[i])], err_mm, {"pw_triceps_us": pw}, events)

    def _tick_isometric(self) -> Tick:
        i = self._i
        t = i * CONTROL_PERIOD_S
        with self._lock:
            pw, events = self._filter(float(self._excitation[i]), t, np.zeros(2))
            if self.supervisor.latched:
                self._tripped = True
                pw = 0.0
                tau = 0.0
            else:
                tau = self.patient.triceps.step(
                    pw, CONTROL_PERIOD_S, angle_rad=LOCK_ELBOW_RAD, shortening_velocity_rad_s=0.0
                )
            self._applied_pw = pw
        measured = tau + TORQUE_SENSOR_NOISE_NM * float(self.patient._rng.standard_normal())
        cols = self._cols
        cols["t"][i] = t
        hand = self.kin.hand(self.data.qpos[0], self.data.qpos[1])
        cols["hand_x"][i], cols["hand_y"][i] = hand
        cols["ref_x"][i], cols["ref_y"][i] = hand
        cols["shoulder"][i] = cols["shoulder_ref"][i] = self.data.qpos[0]
        cols["elbow"][i] = cols["elbow_ref"][i] = cols["ilc_v"][i] = LOCK_ELBOW_RAD
        cols["pw_triceps_us"][i] = pw
        cols["tau_fes_nm"][i] = tau
        cols["torque_measured_nm"][i] = measured
        cols["ref_z"][i] = TABLE_HEIGHT_M
        fatigue = self.patient.triceps.fatigue
        cols["fitness"][i] = fatigue.fitness if fatigue is not None else 1.0
        self._i += 1
        return Tick(t, "hold", 0.0, {"pw_triceps_us": pw}, events)

    def _end(self, plan: TrialPlan) -> TrialResult:
        self._last_trial_index = self._index
        cols = self._samples.columns()
        if plan.label == "identification":
            return self._end_identification(cols)
        ref = self._ref
        err_mm = cols["error_mm"]
        rms = float(np.sqrt(np.mean(err_mm**2)))
        e_sh = cols["shoulder_ref"] - cols["shoulder"]
        e_el = cols["elbow_ref"] - cols["elbow"]
        joint_rms = {
            # hand displacement each joint's error alone would cause, mm
            "shoulder": float(1000 * self.kin.length_m * np.sqrt(np.mean(e_sh**2))),
            "elbow": float(1000 * self.kin.l_f * np.sqrt(np.mean(e_el**2))),
        }
        pw = cols["pw_triceps_us"]
        move = ref.phase > 0.5
        vol = np.maximum(cols["tau_voluntary_nm"][move], 0.0).sum()
        fes = np.maximum(cols["tau_fes_nm"][move], 0.0).sum()
        share = float(vol / (vol + fes)) if vol + fes > 0 else 0.0
        limit = self.supervisor.limits.pulse_width_limit_us
        gain_scale = 1.0
        learned = plan.label == "assisted" and not self._tripped
        if learned:
            gain_scale = self._learn(plan, ref, e_el, rms)
            self._trials_learned += 1
        if not self._tripped:
            self.patient.recovery = self.patient.recovery.after_trial(min(1.0, max(0.0, share)))
        metrics = {
            "rms_error_mm": rms,
            "rms_error_elbow_rad": float(np.sqrt(np.mean(e_el**2))),
            "rms_error_shoulder_rad": float(np.sqrt(np.mean(e_sh**2))),
            "final_error_mm": float(err_mm[-1]),
            "mean_pulse_width_us": float(np.mean(pw)),
            "peak_pulse_width_us": float(np.max(pw)),
            "saturated_share": float(np.mean(pw >= limit - 1e-9))
            if plan.label == "assisted"
            else 0.0,
            "voluntary_share": share,
            "mean_fes_torque_nm": float(np.mean(cols["tau_fes_nm"])),
            "end_fitness": float(cols["fitness"][-1]),
            "task_angle_deg": float(_angle(plan)),
            "task_movement_s": MOVEMENT_S[_speed(plan)],
            "unassisted_block": {"start": 0.0, "end": 1.0}.get(plan.block, -1.0),
            "ilc_gain_scale": gain_scale,
            "ilc_updated": 1.0 if learned else 0.0,
            "voluntary_capacity": self.patient.capacity,
        }
        return TrialResult(
            index=self._index,
            rms_error=rms,
            joint_rms_error=joint_rms,
            metrics=metrics,
            samples=cols,
            duration_s=float(self._n * CONTROL_PERIOD_S),
        )

    def _learn(self, plan: TrialPlan, ref: PlanarReference, e_el: FloatArray, rms: float) -> float:
        """ILC update of ``v`` for this task; returns the gain scale used."""
        key = plan.task
        v = self._v[key]
        scale = 1.0
        if self.protocol.assist_as_needed:
            scale = min(1.0, rms / self.protocol.target_error_mm)
        law = self._law(key, v.shape[0])
        step = law.update(v[:, None], e_el[:, None])[:, 0] - v
        v_next = v + scale * step
        if self.protocol.assist_as_needed and rms < self.protocol.target_error_mm:
            fade = AAN_FADE * (1.0 - rms / self.protocol.target_error_mm)
            v_next = ref.elbow + (1.0 - fade) * (v_next - ref.elbow)
        self._v[key] = np.clip(
            v_next, ref.elbow - MAX_REFERENCE_SHIFT_RAD, ref.elbow + MAX_REFERENCE_SHIFT_RAD
        )
        return scale

    def _end_identification(self, cols: dict[str, FloatArray]) -> TrialResult:
        metrics: dict[str, float] = {
            "mean_pulse_width_us": float(np.mean(cols["pw_triceps_us"])),
            "peak_pulse_width_us": float(np.max(cols["pw_triceps_us"])),
            "end_fitness": float(cols["fitness"][-1]),
        }
        if not self._tripped:
            fit = fit_hammerstein(
                cols["pw_triceps_us"], cols["torque_measured_nm"], CONTROL_PERIOD_S
            )
            self._identified_model = {
                "muscle": "triceps",
                **fit.as_dict(),
                "trial_index": self._index,
            }
            self._set_model(fit.params)
            metrics["vaf_percent"] = fit.vaf_percent
            err = identification_error(
                self.patient.triceps,
                self.controller_muscle,
                self.supervisor.limits.pulse_width_limit_us,
                truth_scale=self.patient.fm(LOCK_ELBOW_RAD, 0.0),
            )
            metrics["id_irc_error_triceps_percent"] = err.irc_error_percent
            metrics["id_lad_error_triceps_percent"] = err.lad_error_percent
            metrics.update({f"fit_{k}": float(v) for k, v in fit.params.items()})
        return TrialResult(
            index=self._index,
            rms_error=0.0,
            joint_rms_error={},
            metrics=metrics,
            samples=cols,
            duration_s=float(self._n * CONTROL_PERIOD_S),
        )

    # ---------------------------------------------------------------- safety
    def applied_commands(self) -> dict[str, float]:
        return {
            "pw_triceps_us": float(self._applied_pw),
            "tau_fes_triceps_nm": float(self.data.ctrl[self._act["fes_triceps"]]),
        }

    def _zero_commands(self) -> None:
        self.data.ctrl[self._act["fes_triceps"]] = 0.0
        self._applied_pw = 0.0
        self.patient.triceps.reset()

    # ---------------------------------------------------------------- memory
    def _get_memory(self) -> dict[str, FloatArray]:
        state: dict[str, FloatArray] = {
            "plan_label": np.array([_LABELS.index(p.label) for p in self.plan], dtype=np.float64),
            "plan_block": np.array([_BLOCKS.index(p.block) for p in self.plan], dtype=np.float64),
            "plan_angle": np.array([_angle(p) for p in self.plan], dtype=np.float64),
            "plan_fast": np.array([_speed(p) == "fast" for p in self.plan], dtype=np.float64),
            "muscle_params": np.array([self.muscle_params[k] for k in NOMINAL_MUSCLE]),
            "recovery": np.array(
                [
                    self.patient.recovery.fast,
                    self.patient.recovery.slow,
                    self.patient.recovery.trials,
                    self.patient.recovery.sessions,
                ]
            ),
            "trials_learned": np.array([float(self._trials_learned)]),
        }
        for key, v in self._v.items():
            state[f"ilc_v_{key}"] = v.copy()
        for key, ref in self._v_reference.items():
            state[REFERENCE_PREFIX + key] = ref.copy()
        return state

    def _set_memory(self, state: dict[str, FloatArray]) -> None:
        labels = np.asarray(state["plan_label"]).astype(int)
        blocks = np.asarray(state["plan_block"]).astype(int)
        angles = np.asarray(state["plan_angle"]).astype(int)
        fast = np.asarray(state["plan_fast"]).astype(bool)
        self.plan = [
            _trial(_LABELS[lab], int(a), "fast" if f else "slow", _BLOCKS[b])
            for lab, b, a, f in zip(labels, blocks, angles, fast, strict=True)
        ]
        params = np.asarray(state["muscle_params"], dtype=np.float64)
        if params.shape != (len(NOMINAL_MUSCLE),) or not np.all(np.isfinite(params)):
            raise ValueError("muscle_params must be 5 finite numbers")
        self._set_model(dict(zip(NOMINAL_MUSCLE, (float(x) for x in params), strict=True)))
        fast_s, slow_s, trials, sessions = (float(x) for x in state["recovery"])
        self.patient.recovery = RecoveryState(
            fast=fast_s, slow=slow_s, trials=int(trials), sessions=int(sessions)
        )
        self._v = {}
        self._v_reference = {}
        for name, arr in state.items():
            for prefix, memory in (("ilc_v_", self._v), (REFERENCE_PREFIX, self._v_reference)):
                if name.startswith(prefix):
                    v = np.asarray(arr, dtype=np.float64)
                    if not np.all(np.isfinite(v)):
                        raise ValueError(f"{name} must be finite")
                    memory[name.removeprefix(prefix)] = v.copy()
        self._trials_learned = int(np.asarray(state.get("trials_learned", [0])).ravel()[0])

    def _trained_tasks(self) -> list[str]:
        """The keys of the tasks this session's assisted trials train, in plan order."""
        return list(dict.fromkeys(p.task for p in self.plan if p.label == "assisted"))

    def _warm_start_memory(self, state: dict[str, FloatArray]) -> list[str]:
        """Each trained task's learned elbow input only: not the plan, model or trial count."""
        notes: list[str] = []
        seen: set[str] = set()
        for p in self.plan:
            if p.label != "assisted" or p.task in seen:
                continue
            seen.add(p.task)
            ref = self._reference(_angle(p), _speed(p))
            v, note = carried_input(
                p.task, state, f"ilc_v_{p.task}", ref.elbow, MAX_REFERENCE_SHIFT_RAD
            )
            if v is not None:
                self._v[p.task] = v
                self._v_reference[p.task] = ref.elbow.copy()
            notes.append(note)
        return notes

    # ---------------------------------------------------------------- viewer
    def _pose_kinematics(self, data: Any) -> None:
        mujoco.mj_kinematics(self.model, data)
        self._place_robot(data)
        mujoco.mj_kinematics(self.model, data)

    def reference_position(self) -> FloatArray:
        i = min(self._i, self._ref.n - 1)
        x, y = self._ref.hand[i]
        if self._current.label == "identification":
            x, y = self.kin.hand_xy(float(self.data.qpos[0]), float(self.data.qpos[1]))
        return np.array([x, y, TABLE_HEIGHT_M], dtype=np.float64)

    def _pose_at(self, data: Any, samples: Mapping[str, FloatArray], i: int) -> None:
        """The stored ``shoulder`` and ``elbow`` columns at sample ``i``."""
        data.qpos[:] = [samples["shoulder"][i], samples["elbow"][i]]

    def add_scene_items(self, scene: Any) -> None:
        """Draw the reference lines of every task of the session (``sim.viz`` hook)."""
        for angle in sorted({_angle(p) for p in self.plan}):
            line = self._reference(angle, "slow").line
            points = np.column_stack([line, np.full(2, TABLE_HEIGHT_M)]).astype(np.float32)
            scene.add_line_segments(
                f"/reference_line_{angle}", points=points[None, :, :], colors=(60, 120, 255)
            )

    def reference_path(self) -> FloatArray:
        """End points of the current reference line, (2, 3) world frame, m."""
        line = self._ref.line
        return np.column_stack([line, np.full(2, TABLE_HEIGHT_M)])


def run_batch(
    protocol: PlanarFesProtocol,
    arm: ArmAnthropometrics,
    seed: int = 0,
    context: Mapping[str, Any] | None = None,
) -> list[TrialResult]:
    """Run the whole session plan as fast as possible (no pacing)."""
    return run_plan(PlanarFesStation(protocol, arm, seed, context=context))


_FIT_UNITS = {
    "peak_torque_nm": ("Nm", "peak torque"),
    "threshold_us": ("us", "recruitment threshold"),
    "saturation_us": ("us", "recruitment saturation"),
    "natural_frequency_rad_s": ("rad/s", "activation natural frequency"),
    "delay_s": ("s", "activation delay"),
}

KIND = StationKind(
    name="planar_fes",
    title="Planar reaching with FES of the triceps and ILC (paper 003, planar)",
    protocol=PlanarFesProtocol,
    factory=PlanarFesStation,
    plan=plan,
    error_unit=PlanarFesStation.error_unit,
    metrics=quantities(
        (
            "rms_error_mm",
            "mm",
            "RMS error",
            "RMS over every sample of the trial (wait and "
            "movement) of the hand's distance from the target spot",
        ),
        ("rms_error_elbow_rad", "rad", "RMS error, elbow", "RMS of elbow reference - angle"),
        (
            "rms_error_shoulder_rad",
            "rad",
            "RMS error, shoulder",
            "RMS of shoulder reference - angle",
        ),
        ("final_error_mm", "mm", "Final error", "hand-to-target distance at the last sample"),
        (
            "mean_pulse_width_us",
            "us",
            "Mean pulse width",
            "triceps, over every sample",
            "mean_pulse_width",
        ),
        (
            "peak_pulse_width_us",
            "us",
            "Peak pulse width",
            "triceps, largest applied",
            "peak_pulse_width",
        ),
        ("saturated_share", "1", "Saturated share", "share of samples at the pulse-width limit"),
        (
            "voluntary_share",
            "1",
            "Voluntary share",
            "patient's share of the extension torque "
            "during the movement: voluntary / (voluntary + FES)",
        ),
        ("mean_fes_torque_nm", "Nm", "Mean FES torque", "stimulated triceps torque, mean"),
        (
            "end_fitness",
            "1",
            "Muscle fitness at the end",
            "1 = fresh, falls with fatigue",
            "fitness",
        ),
        ("task_angle_deg", "deg", "Task line angle", "inclination of the reference line"),
        ("task_movement_s", "s", "Task movement time", "duration of the reaching movement"),
        ("unassisted_block", "1", "Unassisted block", "0 start, 1 end, -1 not unassisted"),
        ("ilc_gain_scale", "1", "ILC gain scale", "assist-as-needed scaling of the gain"),
        ("ilc_updated", "1", "ILC updated", "1 when the trial updated the ILC memory"),
        ("voluntary_capacity", "1", "Voluntary capacity", "virtual patient's capacity, 0-1"),
        ("vaf_percent", "%", "Variance accounted for", "identification: the fit's VAF"),
        (
            "id_irc_error_triceps_percent",
            "%",
            "Identification error, triceps recruitment",
            "identification: RMS over 0..limit of identified minus true steady torque, "
            "% of true peak",
        ),
        (
            "id_lad_error_triceps_percent",
            "%",
            "Identification error, triceps activation",
            "identification: |identified / true LAD natural frequency - 1|",
        ),
        *(
            (f"fit_{name}", unit, f"Identified {what}", "identification: fitted parameter")
            for name, (unit, what) in _FIT_UNITS.items()
        ),
    ),
    commands=quantities(("pw_triceps_us", "us", "Triceps pulse width")),
    telemetry=(),
    samples=PlanarFesStation.sample_schema,
    unassisted_tasks={
        task_key(a, s): f"{a} deg line, {s} ({MOVEMENT_S[s]:g} s)" for a, s in STANDARD_TASKS
    },
    muscles=("triceps",),
)
