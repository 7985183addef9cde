"""Station ``exo3d_fes``: 5-DOF arm in an unweighing exoskeleton with FES (paper 003, 3-D).

The plant (:mod:`sim.plants.arm5`, eq. 11) is the "true" patient: its
Hammerstein muscles (anterior deltoid on joint b, triceps on joint e; IRC, LAD
with delay, ``F_m`` and fatigue), its anterior deltoid axis, spastic reflexes and
voluntary effort differ from what the controller knows. The controller knows
the *identified* model: Hammerstein fits of isometric staircase tests on the
plant's muscles (:meth:`Exo3dFesStation.record_identification`), the
deltoid axis fitted from elbow positions under deltoid stimulation
(:meth:`Exo3dFesStation.identify_deltoid_axis`), the arm's segment masses and the
relaxed elbow tone fitted to static holds and a slow excitation
(:meth:`Exo3dFesStation.record_arm_identification`, :func:`sim.identify.fit_arm`),
no voluntary help on b and e. For every patient, a population patient or a legacy one
(the protocol's impairment, a clinical patient, the fidelity bench's participants),
these come from the session's own tests alone
(:meth:`Exo3dFesStation.identification_data`).

Per control period (40 Hz, the stimulation pulse rate) the station

1. reads the joint angles (with resolver noise) and rates;
2. runs PD feedback on joints b and e around the ILC input ``v_k`` (the serial
   arrangement of paper 003, Fig. 18: the ILC output is the reference of the
   feedback loop): ``tau* = K_p (v - q) + K_d (q*' - q')``;
3. turns the desired torque into pulse width through the *identified* inverse
   recruitment curve of each muscle (the triceps can only extend), lets the
   safety supervisor clip it to the patient's maximum, and drives the true
   Hammerstein muscles;
4. applies the spastic stretch reflexes, sets the virtual patient's voluntary
   drive on all joints (enough on a, c, d to do the task; impaired on b, e) and
   advances the physics one period.

After each trial the ILC updates ``v`` (only b and e: mask ``diag{0,1,0,0,1}``):

- ``phase_lead``: eq. (9), ``v_{k+1}(t) = v_k(t) + L e_k(t + lambda)``;
- ``newton``: eqs. (12)-(19): the closed loop (12) of the identified model
  (:class:`sim.stations.exo3d_loop.Exo3dClosedLoop`) is linearized along the
  recorded trial (16)-(17) and ``e_k = g'(v_k) dv`` (18) is solved by
  norm-optimal ILC (19) on it (:class:`sim.ilc_newton.NewtonILC`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from sim.identify import (
    ArmFit,
    ArmRecording,
    HammersteinFit,
    IsometricRecording,
    arm_excitation,
    fit_arm,
    fit_hammerstein,
    identification_error,
    record_arm,
    record_isometric,
    settling_time_s,
    staircase,
)
from sim.ilc import PhaseLead
from sim.ilc_newton import NewtonILC
from sim.kinds import StationKind, quantities
from sim.muscle import (
    MAX_PULSE_WIDTH_US,
    FatigueModel,
    ForceLengthVelocity,
    HammersteinMuscle,
    SpasticReflex,
)
from sim.patient import JOINT_NAMES, ArmAnthropometrics, RecoveryState, VirtualPatient
from sim.plants.arm5 import (
    EXO_ARMATURE,
    FES_ACTUATORS,
    HOME_POSE,
    VOLUNTARY_ACTUATORS,
    ArmDynamics,
    build_arm5,
    deltoid_axis,
    joint_dof_indices,
    joint_qpos_indices,
    set_voluntary_impedance,
    spring_support_fraction,
)
from sim.population import (
    ARM_COM_SD,
    ARM_INERTIA_SD,
    ARM_MASS_SD,
    PRESETS,
    MuscleTruth,
    from_record,
)
from sim.protocol import Exo3dFesProtocol
from sim.runner import run_batch as run_plan
from sim.safety import SafetyEvent, SafetyLimits, SafetySupervisor
from sim.samples import SampleBuffer
from sim.station import (
    REFERENCE_PREFIX,
    BaseStation,
    BodyPose,
    FloatArray,
    Tick,
    TrialPlan,
    TrialResult,
    body_poses_of,
    carried_input,
    warm_start_from_context,
)
from sim.stations.exo3d_loop import Exo3dClosedLoop, MuscleModel
from sim.trajectories import ReachReference, reach_reference
from sim.workspace import (
    DeltoidAxisFit,
    ReachCapacity,
    fit_deltoid_axis,
    identify_workspace,
    tilt_from_axis,
)

__all__ = ["KIND", "UNASSISTED_TASKS", "Exo3dFesStation", "plan", "run_batch"]

CONTROL_PERIOD_S = 0.025
#: Peak stimulated torques, Nm (defaults; paper 003 gives no figure).
DELTOID_PEAK_TORQUE_NM = 10.0
TRICEPS_PEAK_TORQUE_NM = 6.0
#: The ILC may shift the feedback reference at most this far from q*, rad (anti-windup).
MAX_REFERENCE_SHIFT_RAD = 1.0
ILC_MASK = (0.0, 1.0, 0.0, 0.0, 1.0)
#: Zero-phase Q-filter cut-off on the phase-lead ILC error, Hz (stops the growth
#: of ~1 Hz components seen over 5+ trials without it).
ILC_CUTOFF_HZ = 0.5
#: Physics step of the controller's model of the arm, s (the plant uses 2.5 ms).
MODEL_TIMESTEP_S = 0.0125
#: Spread of a legacy true patient around the nominal values (defaults): relative SD
#: of peak torques and LAD frequency, and SD of the deltoid axis tilt (rad).
TRUE_SPREAD = 0.15
AXIS_TILT_SD_RAD = 0.08
#: The controllers' force-length-velocity factor F_m of each muscle (defaults).
NOMINAL_FM = {
    "deltoid": ForceLengthVelocity(optimal_angle_rad=1.2, width_rad=1.8),
    "triceps": ForceLengthVelocity(optimal_angle_rad=1.4, width_rad=1.8),
}
#: LAD natural frequency the identification test is timed for (paper 003: 2.7 rad/s), and
#: the models kept when identification fails (defaults).
NOMINAL_LAD_RAD_S = 2.7
NOMINAL_MUSCLES = {
    name: {
        "peak_torque_nm": peak,
        "threshold_us": 40.0,
        "saturation_us": 250.0,
        "natural_frequency_rad_s": NOMINAL_LAD_RAD_S,
        "delay_s": 0.02,
    }
    for name, peak in (("deltoid", 10.0), ("triceps", 6.0))
}
#: Isometric identification test: duration s, torque sensor noise Nm, and the VAF below
#: which a fit is refused (defaults).
IDENTIFICATION_S = 20.0
TORQUE_SENSOR_NOISE_NM = 0.03
MIN_IDENTIFICATION_VAF_PERCENT = 60.0
#: The arm test (sim.identify.record_arm): excitation length s, angle and torque sensor
#: noise (defaults), the VAF below which the arm fit is refused, and the range of each
#: fitted segment mass, times the tables' value, outside which it is refused.
ARM_EXCITATION_S = 30.0
ANGLE_SENSOR_NOISE_RAD = 0.001
MIN_ARM_VAF_PERCENT = 80.0
ARM_MASS_RANGE = (0.25, 4.0)
#: Longest delay the controllers' model keeps, s: the discrete closed loop of eq. (12)
#: holds at most one control period of delay (longer identified delays are cut to this).
MAX_MODEL_DELAY_S = 0.9 * CONTROL_PERIOD_S
#: Hand-to-sphere distance at which the patient's score for a sample is zero, m.
SCORE_ZERO_AT_M = 0.05
#: The standardized unassisted tracking tasks at the start and end of a session
#: (paper 003: four, recorded with no FES); this choice of four is a default.
UNASSISTED_TASKS: tuple[tuple[str, float], ...] = (
    ("front", 0.8),
    ("side", 0.8),
    ("between", 0.8),
    ("front", 1.0),
)
_B, _E = 1, 4
_BE = [_B, _E]
_PHASES = ("wait", "move", "hold")


def _build_schema() -> dict[str, tuple[str, str]]:
    schema: dict[str, tuple[str, str]] = {"t": ("s", "time since trial start")}
    for j in JOINT_NAMES:
        schema[f"q_ref_{j}"] = ("rad", f"reference angle of joint {j} (q*)")
    for j in JOINT_NAMES:
        schema[f"q_{j}"] = ("rad", f"measured angle of joint {j}")
    for j in JOINT_NAMES:
        schema[f"qd_{j}"] = ("rad/s", f"angular rate of joint {j}")
    for ax in "xyz":
        schema[f"hand_{ax}"] = ("m", f"hand centre {ax}, world frame")
    for ax in "xyz":
        schema[f"ref_{ax}"] = ("m", f"reference sphere {ax}, world frame")
    schema["ilc_v_b"] = ("rad", "ILC input of joint b: its feedback reference (v_k)")
    schema["ilc_v_e"] = ("rad", "ILC input of joint e: its feedback reference (v_k)")
    schema["pw_deltoid_us"] = ("us", "anterior deltoid pulse width applied")
    schema["pw_triceps_us"] = ("us", "triceps pulse width applied")
    schema["tau_fes_b"] = ("Nm", "stimulated torque on joint b (shoulder flexion +)")
    schema["tau_fes_e"] = ("Nm", "stimulated torque on joint e (negative = extension)")
    return schema


def _spread(rng: np.random.Generator, sd: float) -> float:
    return float(np.clip(1.0 + sd * rng.standard_normal(), 1.0 - 2.5 * sd, 1.0 + 2.5 * sd))


def task_key(task: str, reach_fraction: float) -> str:
    """The key of one of the patient's nine tasks: ``front_0.8``."""
    return f"{task}_{float(reach_fraction):g}"


def _trial(label: str, task: str, fraction: float, block: str) -> TrialPlan:
    return TrialPlan(
        label, block, task_key(task, fraction), {"task": task, "reach_fraction": float(fraction)}
    )


def plan(protocol: Exo3dFesProtocol, context: Mapping[str, Any] | None = None) -> list[TrialPlan]:
    """The assisted trials on the trained task, with the unassisted tests around them if asked."""
    trials = [
        _trial("assisted", protocol.task, protocol.reach_fraction, "assisted")
    ] * protocol.trials
    if protocol.unassisted_tracking:
        start = [_trial("unassisted", t, f, "start") for t, f in UNASSISTED_TASKS]
        end = [_trial("unassisted", t, f, "end") for t, f in UNASSISTED_TASKS]
        trials = start + trials + end
    return trials


class Exo3dFesStation(BaseStation):
    """The 3-D FES station: PD feedback with phase-lead or Newton-method ILC (paper 003).

    Parameters
    ----------
    protocol : Exo3dFesProtocol
        Session parameters.
    arm : ArmAnthropometrics
        The patient's arm.
    seed : int
        Session seed, combined with ``protocol.seed`` for the virtual patient.

    Attributes
    ----------
    model : mujoco.MjModel
        The plant (public so a viewer can read its geoms).
    data : mujoco.MjData
        The plant's state.
    control_model : mujoco.MjModel
        The controller's (identified) arm model.
    workspace : sim.workspace.Workspace
        The patient's identified workspace (end points of the nine references).
    reference : sim.trajectories.ReachReference
        The task of this session.
    """

    kind = "exo3d_fes"
    control_period_s = CONTROL_PERIOD_S
    error_unit = "rad"
    sample_schema = _build_schema()

    def __init__(
        self,
        protocol: Exo3dFesProtocol,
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
        entropy = np.random.SeedSequence([int(seed), int(protocol.seed)])
        patient_seed, truth_seed = (int(s) for s in entropy.generate_state(2))
        truth = np.random.default_rng(truth_seed)
        #: the population patient (sim.population) when the context names one, else None:
        #: then the patient is the protocol's (impairment, spasticity, tone) with spread
        self.virtual_patient = from_record(context.get("virtual_patient"))
        draw = self.virtual_patient
        stored_recovery = context.get("recovery")
        if draw is not None:
            recovery = (
                RecoveryState.from_dict(stored_recovery).next_session()
                if stored_recovery
                else draw.recovery()
            )
            draw = draw.session(recovery.sessions)
            # voluntary help on b and e: capacity (impairment, recovery) times participation
            self.voluntary_capacity = recovery.capacity(draw.impairment)
            self.effort_impairment = 1.0 - self.voluntary_capacity * draw.participation
            self.spasticity = draw.spasticity
            self.elbow_tone_nm_per_rad = draw.elbow_tone_nm_per_rad
        else:
            recovery = RecoveryState()
            self.voluntary_capacity = 1.0 - protocol.impairment
            self.effort_impairment = protocol.impairment
            self.spasticity = protocol.spasticity
            self.elbow_tone_nm_per_rad = protocol.elbow_tone_nm_per_rad
        #: the patient's recovery (sim.patient.RecoveryState), updated after every trial of a
        #: population patient; its capacity sets the voluntary help on b and e
        self.recovery = recovery

        # ---- the true patient (the plant)
        self.true_axis_tilt = (
            float(AXIS_TILT_SD_RAD * truth.standard_normal()),
            float(AXIS_TILT_SD_RAD * truth.standard_normal()),
        )
        self.support_fraction = spring_support_fraction(arm, protocol.support_fraction)
        #: the true arm's segments: the tables' for a legacy patient, a population
        #: patient's own departure from them (reproducible from its preset and seed)
        self.true_dynamics = ArmDynamics.from_anthropometrics(arm)
        if draw is not None:
            arm_rng = np.random.default_rng([draw.seed, PRESETS.index(draw.preset), 61])
            self.true_dynamics = self.true_dynamics.perturbed(
                arm_rng, ARM_MASS_SD, ARM_COM_SD, ARM_INERTIA_SD
            )
        self.model = build_arm5(
            arm,
            self.support_fraction,
            deltoid_axis_tilt=self.true_axis_tilt,
            dynamics=self.true_dynamics,
        )
        self.data = mujoco.MjData(self.model)
        self._qidx = joint_qpos_indices(self.model)
        self._didx = joint_dof_indices(self.model)
        self._fes_ids = np.array([self.model.actuator(n).id for n in FES_ACTUATORS])
        self._vol_ids = np.array([self.model.actuator(n).id for n in VOLUNTARY_ACTUATORS])
        self._body_ids = list(range(1, self.model.nbody))
        self._nstep = max(1, round(CONTROL_PERIOD_S / self.model.opt.timestep))
        wn = HammersteinMuscle(1.0).natural_frequency_rad_s
        #: the controllers' F_m (nominal); the plant's is shifted for a population patient
        self._fm_model = dict(NOMINAL_FM)
        self._fm = dict(NOMINAL_FM)
        self._truths: dict[str, MuscleTruth] | None = None
        if draw is not None:
            self._truths = dict(draw.muscles)
            self._fm = {
                name: self._truths[name].force_length_velocity(NOMINAL_FM[name])
                for name in NOMINAL_FM
            }
        self._true_params = {
            name: {
                "peak_torque_nm": peak
                * _spread(truth, TRUE_SPREAD)
                * (1 - 0.3 * protocol.impairment),
                "threshold_us": float(truth.uniform(30.0, 60.0)),
                "saturation_us": float(truth.uniform(210.0, 260.0)),
                "natural_frequency_rad_s": wn * _spread(truth, TRUE_SPREAD),
                "delay_s": float(truth.uniform(0.015, 0.022)),
            }
            for name, peak in (
                ("deltoid", DELTOID_PEAK_TORQUE_NM),
                ("triceps", TRICEPS_PEAK_TORQUE_NM),
            )
        }
        if self._truths is not None:
            self._true_params = {n: t.hammerstein_params() for n, t in self._truths.items()}
        self.deltoid = self._true_muscle("deltoid")
        self.triceps = self._true_muscle("triceps")
        self.reflex = {
            "b": SpasticReflex(gain_nm_s_per_rad=1.5 * self.spasticity, threshold_rad_s=0.3),
            "e": SpasticReflex(gain_nm_s_per_rad=3.0 * self.spasticity, threshold_rad_s=0.2),
        }
        self.patient = VirtualPatient(
            self.effort_impairment,
            patient_seed,
            trial_variation=0.1,
            tone_stiffness_nm_per_rad=self.elbow_tone_nm_per_rad,
        )

        # ---- what the controller knows (identified model)
        #: the isometric tests the muscle models were identified from: the session's own
        #: (recorded on the plant) for every patient, population or legacy, or the ones
        #: the context gives back; the controllers never read the plant's parameters
        self.identification_recordings: dict[str, IsometricRecording] = {}
        self.identification_fits: dict[str, HammersteinFit] = {}
        self._events: list[SafetyEvent] = []
        given = context.get("identification_recordings") or {}
        muscles_given = {n: r for n, r in given.items() if n in ("deltoid", "triceps")}
        self.identification_recordings = (
            {n: IsometricRecording.from_dict(r) for n, r in muscles_given.items()}
            if muscles_given
            else self.record_identification(patient_seed)
        )
        self.identified = self._identify(self.identification_recordings)
        self.identified = {n: self._within_limit(n, p) for n, p in self.identified.items()}
        self.id_deltoid = HammersteinMuscle.from_params(self.identified["deltoid"])
        self.id_triceps = HammersteinMuscle.from_params(self.identified["triceps"])
        given_axis = given.get("deltoid_axis")
        #: the deltoid axis test: elbow positions under deltoid stimulation, m (N, 3)
        self.axis_recording = (
            np.asarray(given_axis["elbow_positions_m"], dtype=np.float64)
            if given_axis
            else self.record_deltoid_axis()
        )
        if self.axis_recording.ndim != 2 or self.axis_recording.shape[1] != 3:
            raise ValueError("deltoid_axis.elbow_positions_m must be (N, 3)")
        self.axis_fit = self.identify_deltoid_axis(elbow_positions_m=self.axis_recording)
        self.identified_axis_tilt = self._axis_tilt(self.axis_fit)
        #: the arm test (holds and slow excitation) the controllers' arm was fitted to
        self.arm_recording = (
            ArmRecording.from_dict(given["arm"])
            if given.get("arm")
            else self.record_arm_identification(patient_seed)
        )
        self.arm_fit: ArmFit | None = None
        #: the controllers' arm: the tables' form with the identified segment masses
        self.identified_dynamics = self._identify_arm(self.arm_recording)
        self.control_model = build_arm5(
            arm,
            self.support_fraction,
            deltoid_axis_tilt=self.identified_axis_tilt,
            timestep=MODEL_TIMESTEP_S,
            dynamics=self.identified_dynamics,
        )
        given_ws = given.get("workspace")
        #: the workspace test: the active joint ranges the patient reached (simulated from
        #: the patient's effort impairment when not given)
        self.reach_capacity = (
            ReachCapacity(
                ranges={j: (float(lo), float(hi)) for j, (lo, hi) in given_ws["ranges"].items()},
                side_angle_rad=float(given_ws["side_angle_rad"]),
            )
            if given_ws
            else ReachCapacity.for_impairment(self.effort_impairment)
        )
        self.workspace = identify_workspace(self.control_model, self.reach_capacity)
        self._references: dict[
            tuple[str, float], tuple[ReachReference, FloatArray, FloatArray]
        ] = {}
        #: the trained task (ILC memory ``v`` belongs to it)
        self.assisted_reference, self._assisted_gravity, self._gravity_ref = self._reference_for(
            protocol.task, protocol.reach_fraction
        )
        self.reference = self.assisted_reference
        super().__init__(
            protocol=protocol,
            supervisor=SafetySupervisor(
                SafetyLimits(max_pulse_width_us=protocol.max_pulse_width_us)
            ),
            plan=plan(protocol),
        )
        self.protocol: Exo3dFesProtocol = protocol
        self.identification_metrics = self._identification_metrics()
        self._n = self.reference.t.shape[0]
        self._kp = np.array([protocol.feedback_kp, protocol.feedback_kp])
        self._kd = np.array([protocol.feedback_kd, protocol.feedback_kd])
        self.phase_lead = PhaseLead(
            protocol.ilc_gain,
            protocol.ilc_lead_samples,
            mask=ILC_MASK,
            cutoff_hz=ILC_CUTOFF_HZ,
            sample_rate_hz=1.0 / CONTROL_PERIOD_S,
        )
        self.newton = NewtonILC(
            protocol.newton_q,
            protocol.newton_r,
            max_inner_iterations=protocol.newton_max_inner_iterations,
            absolute_tolerance=protocol.newton_tolerance_rad,
        )
        self._loop: Exo3dClosedLoop | None = None

        self._label = "assisted"
        #: the key of the trained task (the ILC memory's task)
        self.trained_task = task_key(protocol.task, protocol.reach_fraction)
        self._v = self.reference.q.copy()
        self._trials_learned = 0
        self._applied_pw = {"pw_deltoid_us": 0.0, "pw_triceps_us": 0.0}
        self._drive = np.zeros((self._n, 5))
        self.pose_bodies = self._body_ids
        self._samples = SampleBuffer(self.sample_schema)
        self._hand_id = self.model.body("hand").id
        self._last_score: float | None = None
        limit = self.supervisor.limits.pulse_width_limit_us
        #: pulse widths at which the identified models have nothing more to give
        self._pw_ceiling = (
            min(limit, self.id_deltoid.saturation_us),
            min(limit, self.id_triceps.saturation_us),
        )
        self._saturated = 0
        self._last_update_s = 0.0
        self._last_update_cpu_s = 0.0
        self.last_newton_inner_iterations: int | None = None
        #: what the ILC starts from: the learned input of the patient's earlier session
        #: (``context["ilc_memory"]``, protocol ``ilc_warm_start``) or nothing, and why
        self.warm_start_notes = warm_start_from_context(
            self, context, enabled=protocol.ilc_warm_start, tasks=[self.trained_task]
        )
        self._home()

    # ----------------------------------------------------------------- helpers
    def _true_muscle(self, name: str) -> HammersteinMuscle:
        if self._truths is not None:
            return self._truths[name].muscle(self._fm[name])
        p = self._true_params[name]
        return HammersteinMuscle(
            p["peak_torque_nm"],
            threshold_us=p["threshold_us"],
            saturation_us=p["saturation_us"],
            natural_frequency_rad_s=p["natural_frequency_rad_s"],
            delay_s=p["delay_s"],
            force_length_velocity=self._fm[name],
            fatigue=FatigueModel(),
        )

    def record_identification(self, seed: int) -> dict[str, IsometricRecording]:
        """Paper 003's isometric staircase test on each stimulated muscle (arm locked).

        Each muscle (a fresh copy of the true one) is held at its home angle and
        given a randomized staircase up to the patient's pulse-width limit; the
        joint torque is recorded with sensor noise.
        """
        rng = np.random.default_rng([int(seed), 31])
        max_us = min(MAX_PULSE_WIDTH_US, self.protocol.max_pulse_width_us)
        tau_s = settling_time_s(NOMINAL_LAD_RAD_S) / 4.0
        out = {}
        for k, name in enumerate(("deltoid", "triceps")):
            u = staircase(IDENTIFICATION_S, CONTROL_PERIOD_S, tau_s, max_us=max_us, seed=seed + k)
            out[name] = record_isometric(
                self._true_muscle(name),
                name,
                u,
                CONTROL_PERIOD_S,
                HOME_POSE["b" if name == "deltoid" else "e"],
                noise_nm=TORQUE_SENSOR_NOISE_NM,
                rng=rng,
            )
        return out

    def identification_data(self) -> dict[str, dict[str, object]]:
        """Every identification test of this session, JSON-able: each muscle's and the arm's.

        Given back as ``context["identification_recordings"]``, it rebuilds the same
        controllers on any patient (the controllers are a function of these data alone).
        """
        out = {n: r.as_dict() for n, r in self.identification_recordings.items()}
        out["deltoid_axis"] = {"elbow_positions_m": self.axis_recording.tolist()}
        out["workspace"] = {
            "ranges": {j: list(r) for j, r in self.reach_capacity.ranges.items()},
            "side_angle_rad": self.reach_capacity.side_angle_rad,
        }
        out["arm"] = self.arm_recording.as_dict()
        return out

    def record_arm_identification(self, seed: int) -> ArmRecording:
        """The arm test on the true arm: static holds at 27 poses, then a slow excitation.

        The robot holds each pose of :data:`sim.identify.ARM_HOLD_POSES` with the springs
        at the session's support and the patient relaxed (their elbow tone acts), then
        moves the arm along :func:`sim.identify.arm_excitation` (the stretch reflexes act
        too); it records the angles and its own torques with sensor noise.
        """
        rng = np.random.default_rng([int(seed), 43])
        tone_k = self.patient.impairment * self.patient.tone_stiffness_nm_per_rad
        tone_rest = self.patient.tone_rest_angle_rad
        reflex_b = SpasticReflex(self.reflex["b"].gain, self.reflex["b"].threshold)
        reflex_e = SpasticReflex(self.reflex["e"].gain, self.reflex["e"].threshold)

        def relaxed(q: FloatArray, qd: FloatArray, dt: float) -> FloatArray:
            out = np.zeros(5)
            out[_B] = reflex_b.step(float(qd[_B]), dt)
            out[_E] = tone_k * (tone_rest - float(q[_E])) - reflex_e.step(-float(qd[_E]), dt)
            return out

        return record_arm(
            self.model,
            arm_excitation(ARM_EXCITATION_S, CONTROL_PERIOD_S, seed),
            CONTROL_PERIOD_S,
            patient_torque=relaxed,
            angle_noise_rad=ANGLE_SENSOR_NOISE_RAD,
            torque_noise_nm=TORQUE_SENSOR_NOISE_NM,
            rng=rng,
        )

    def _identify_arm(self, recording: ArmRecording) -> ArmDynamics:
        """The controllers' arm from the arm test (:func:`sim.identify.fit_arm`).

        A fit whose torques it accounts for poorly (VAF below
        :data:`MIN_ARM_VAF_PERCENT`) or whose segment masses leave
        :data:`ARM_MASS_RANGE` times the tables' is refused: the tables' arm is kept
        and an ``identification_failure`` event says so.
        """
        tables = ArmDynamics.from_anthropometrics(self.arm)
        fit = fit_arm(recording, self.arm, self.support_fraction, self.identified_axis_tilt)
        lo, hi = ARM_MASS_RANGE
        masses_ok = all(
            np.isfinite(m) and lo * t <= m <= hi * t
            for m, t in zip(fit.masses_kg, tables.masses, strict=True)
        )
        vaf = min(fit.hold_vaf_percent, fit.excitation_vaf_percent)
        if not masses_ok or not vaf >= MIN_ARM_VAF_PERCENT:
            masses = ", ".join(f"{m:.2f}" for m in fit.masses_kg)
            self._events.append(
                SafetyEvent(
                    "identification_failure",
                    f"arm: masses {masses} kg, VAF {vaf:.0f} %; the tables' arm used",
                    0.0,
                )
            )
            return tables
        self.arm_fit = fit
        return ArmDynamics.unit_form(self.arm).with_masses(fit.masses_kg)

    def _within_limit(self, name: str, params: Mapping[str, float]) -> dict[str, float]:
        """An identified muscle model that fits the stimulator: saturation at most 300 us.

        A model whose saturation lies above the 300 us limit asks for pulse widths no
        stimulator may give: it is capped there (threshold kept below it) and a
        ``saturation`` event names the muscle, never an exception.
        """
        out = dict(params)
        sat = float(out["saturation_us"])
        if sat > MAX_PULSE_WIDTH_US:
            self._events.append(
                SafetyEvent(
                    "saturation",
                    f"{name}: identified saturation {sat:.1f} us above the "
                    f"{MAX_PULSE_WIDTH_US:.0f} us limit; model capped there",
                    0.0,
                )
            )
            out["saturation_us"] = MAX_PULSE_WIDTH_US
        out["threshold_us"] = float(
            np.clip(float(out["threshold_us"]), 0.0, out["saturation_us"] - 20.0)
        )
        return out

    @staticmethod
    def _axis_tilt(fit: DeltoidAxisFit) -> tuple[float, float]:
        """The identified deltoid axis tilt, kept inside the arm model's +-0.75 rad."""
        yaw, pitch = tilt_from_axis(fit.axis)
        return (float(np.clip(yaw, -0.75, 0.75)), float(np.clip(pitch, -0.75, 0.75)))

    def _identify(
        self, recordings: Mapping[str, IsometricRecording]
    ) -> dict[str, dict[str, float]]:
        """Hammerstein fits of the recordings; the controllers' muscle models.

        The fitted peak is divided by the controllers' (nominal) F_m at the test
        angle. A muscle whose fit accounts for less than
        :data:`MIN_IDENTIFICATION_VAF_PERCENT` of the torque variance (or that
        gave no torque) keeps the nominal model and raises an
        ``identification_failure`` event.
        """
        out: dict[str, dict[str, float]] = {}
        for name in ("deltoid", "triceps"):
            rec = recordings.get(name)
            fit = None
            if rec is not None and rec.torque_nm.shape[0] >= 20 and np.ptp(rec.torque_nm) > 0.05:
                fit = fit_hammerstein(rec.pulse_width_us, rec.torque_nm, rec.dt)
            if fit is None or fit.vaf_percent < MIN_IDENTIFICATION_VAF_PERCENT:
                vaf = "no torque" if fit is None else f"VAF {fit.vaf_percent:.0f} %"
                self._events.append(
                    SafetyEvent("identification_failure", f"{name}: {vaf}; nominal model used", 0.0)
                )
                out[name] = dict(NOMINAL_MUSCLES[name])
                continue
            self.identification_fits[name] = fit
            params = dict(fit.params)
            at = self._fm_model[name](rec.angle_rad if rec is not None else 0.0, 0.0)
            params["peak_torque_nm"] = params["peak_torque_nm"] / max(at, 0.05)
            # the closed loop of eq. (12) (Newton ILC) models at most one period of delay
            params["delay_s"] = min(params["delay_s"], MAX_MODEL_DELAY_S)
            out[name] = params
        return out

    def _identification_metrics(self) -> dict[str, float]:
        """VAF of each fit and its error against the hidden true muscle (every trial's metrics)."""
        metrics: dict[str, float] = {}
        limit = self.supervisor.limits.pulse_width_limit_us
        for name, model in (("deltoid", self.id_deltoid), ("triceps", self.id_triceps)):
            fit = self.identification_fits.get(name)
            metrics[f"id_vaf_{name}_percent"] = fit.vaf_percent if fit is not None else 0.0
            err = identification_error(self._true_muscle(name), model, limit)
            metrics[f"id_irc_error_{name}_percent"] = err.irc_error_percent
            metrics[f"id_lad_error_{name}_percent"] = err.lad_error_percent
        metrics.update(self._arm_identification_metrics())
        metrics["id_failed"] = float(any(e.cause == "identification_failure" for e in self._events))
        return metrics

    def _arm_identification_metrics(self) -> dict[str, float]:
        """Relative error of the controllers' arm against the hidden true one, per group.

        Gravity: the two first moments (:meth:`ArmDynamics.first_moments`), norm of the
        difference over the true norm. Inertia: the arm's own joint-space inertia
        (without the exoskeleton's armature) on b and e at the home pose, RMS of the
        relative errors. Tone: identified minus true relaxed elbow tone, Nm/rad.
        """
        true_h = np.array(self.true_dynamics.first_moments(self.arm))
        id_h = np.array(self.identified_dynamics.first_moments(self.arm))
        gravity = 100.0 * float(np.linalg.norm(id_h - true_h) / np.linalg.norm(true_h))
        diag = []
        for model in (self.model, self.control_model):
            d = mujoco.MjData(model)
            mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
            mujoco.mj_forward(model, d)
            full = np.zeros((model.nv, model.nv))
            mujoco.mj_fullM(model, d, full)
            dofs = joint_dof_indices(model)[_BE]
            diag.append(np.diag(full)[dofs] - EXO_ARMATURE)
        inertia = 100.0 * float(np.sqrt(np.mean((diag[1] / diag[0] - 1.0) ** 2)))
        true_tone = self.patient.impairment * self.patient.tone_stiffness_nm_per_rad
        fit = self.arm_fit
        return {
            "id_arm_gravity_error_percent": gravity,
            "id_arm_inertia_error_percent": inertia,
            "id_arm_tone_error_nm_per_rad": (fit.tone_nm_per_rad - true_tone) if fit else 0.0,
            "id_arm_vaf_percent": (
                min(fit.hold_vaf_percent, fit.excitation_vaf_percent) if fit else 0.0
            ),
        }

    def _home(self) -> None:
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        mujoco.mj_forward(self.model, self.data)

    def _residual_gravity(self, q: FloatArray, model: mujoco.MjModel) -> FloatArray:
        """Gravity load left by the springs, ``G_u + K_u`` of eq. (11), at poses ``q`` (N, 5).

        ``model`` is the controllers' (identified) arm or the plant's (the patient knows
        their own arm).
        """
        m = model
        d = mujoco.MjData(m)
        qidx, didx = joint_qpos_indices(m), joint_dof_indices(m)
        out = np.zeros((q.shape[0], 5))
        for i, qi in enumerate(q):
            d.qpos[qidx] = qi
            mujoco.mj_forward(m, d)
            out[i] = (d.qfrc_bias - d.qfrc_gravcomp)[didx]  # zero velocity: gravity only
        return out

    def _reference_for(
        self, task: str, fraction: float
    ) -> tuple[ReachReference, FloatArray, FloatArray]:
        """One of the patient's nine tasks: reference and residual gravity load along it.

        The load twice: in the controllers' identified arm and in the true arm (the
        virtual patient's own effort compensates the latter).
        """
        key = (task, float(fraction))
        if key not in self._references:
            ref = reach_reference(
                self.control_model,
                task=task,  # type: ignore[arg-type]
                reach_fraction=fraction,
                movement_s=self.protocol.movement_s,
                padding_s=self.protocol.padding_s,
                control_period_s=CONTROL_PERIOD_S,
                workspace=self.workspace,
            )
            self._references[key] = (
                ref,
                self._residual_gravity(ref.q, self.control_model),
                self._residual_gravity(ref.q, self.model),
            )
        return self._references[key]

    def _muscle_model(self, name: str) -> MuscleModel:
        p = self.identified[name]
        muscle = self.id_deltoid if name == "deltoid" else self.id_triceps
        return MuscleModel(
            peak_torque_nm=p["peak_torque_nm"],
            natural_frequency_rad_s=p["natural_frequency_rad_s"],
            delay_s=p["delay_s"],
            max_activation=float(muscle.recruitment(self.supervisor.limits.pulse_width_limit_us)),
            force_length_velocity=self._fm_model[name],
        )

    def closed_loop_model(self) -> Exo3dClosedLoop:
        """The identified closed loop (eq. 12) of this session's reference, built once."""
        if self._loop is None:
            nominal = self._nominal_patient()
            set_voluntary_impedance(self.control_model, nominal.stiffness, nominal.damping)
            ref = self.assisted_reference
            drive = np.array(
                [
                    nominal.drive(ref.q[i], ref.qd[i], self._assisted_gravity[i])
                    for i in range(self._n)
                ]
            )
            self._loop = Exo3dClosedLoop(
                self.control_model,
                CONTROL_PERIOD_S,
                ref.qd,
                drive,
                self._kp,
                self._kd,
                self._muscle_model("deltoid"),
                self._muscle_model("triceps"),
            )
        return self._loop

    def _nominal_patient(self) -> VirtualPatient:
        """The patient the controllers' closed loop (eq. 12) assumes.

        Every patient, population or legacy: no voluntary help on b and e (the
        patient's capacity and participation are hidden; the ILC learns what help
        there is) and the relaxed elbow tone the arm test identified. A legacy
        patient's impairment and tone are the protocol's, but they are the plant's
        own parameters all the same: the controllers do not read them.
        """
        fit = self.arm_fit
        return VirtualPatient(
            1.0,
            0,
            trial_variation=0.0,
            tone_stiffness_nm_per_rad=fit.tone_nm_per_rad if fit is not None else 0.0,
            tone_rest_angle_rad=fit.tone_rest_rad if fit is not None else 2.2,
        )

    def identify_deltoid_axis(
        self, seconds: float = 3.0, elbow_positions_m: FloatArray | None = None
    ) -> DeltoidAxisFit:
        """Fit a plane to the elbow positions under deltoid stimulation (the axis test).

        ``elbow_positions_m`` (N, 3): a recorded test (:meth:`record_deltoid_axis`);
        recorded now on the plant when not given. Fitted by
        :func:`sim.workspace.fit_deltoid_axis`.
        """
        points = (
            self.record_deltoid_axis(seconds) if elbow_positions_m is None else elbow_positions_m
        )
        return fit_deltoid_axis(np.asarray(points, dtype=np.float64), deltoid_axis())

    def record_deltoid_axis(self, seconds: float = 3.0) -> FloatArray:
        """Stimulate the anterior deltoid alone and record the elbow positions, m (N, 3).

        The exoskeleton holds joints a, c, d, e (stiff impedance) while a ramp of
        deltoid stimulation raises the arm; the elbow positions carry 2 mm
        measurement noise. Runs on a copy of the plant's state.
        """
        model, data = self.model, mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        hold = np.array([40.0, 0.0, 40.0, 5.0, 40.0])
        set_voluntary_impedance(model, hold, 0.2 * hold)
        home = np.array([HOME_POSE[j] for j in JOINT_NAMES])
        muscle = self._true_muscle("deltoid")
        rng = np.random.default_rng(self.protocol.seed + 17)
        points = []
        n = round(seconds / CONTROL_PERIOD_S)
        for k in range(n):
            pw = 60.0 + 180.0 * k / n
            q = data.qpos[self._qidx]
            qd = data.qvel[self._didx]
            data.ctrl[self._fes_ids] = [muscle.step(pw, CONTROL_PERIOD_S, q[_B], qd[_B]), 0.0]
            data.ctrl[self._vol_ids] = hold * home
            mujoco.mj_step(model, data, nstep=self._nstep)
            points.append(data.body("forearm").xpos + 0.002 * rng.standard_normal(3))
        set_voluntary_impedance(model, np.zeros(5), np.zeros(5))
        return np.array(points, dtype=np.float64)

    # ---------------------------------------------------------------- trials
    def _begin(self, plan: TrialPlan) -> None:
        index = self._index
        self._home()
        rest = self.protocol.rest_s if index > 0 else 0.0
        self.deltoid.rest(rest)
        self.triceps.rest(rest)
        for reflex in self.reflex.values():
            reflex.reset()
        self.patient.begin_trial(index)
        set_voluntary_impedance(self.model, self.patient.stiffness, self.patient.damping)
        self._label = plan.label
        self.reference, _, self._gravity_ref = self._reference_for(
            str(plan.params["task"]), float(plan.params["reach_fraction"])
        )
        ref = self.reference
        self._drive = np.array(
            [self.patient.drive(ref.q[i], ref.qd[i], self._gravity_ref[i]) for i in range(self._n)]
        )
        self._samples.start(self._n)
        self._saturated = 0

    @property
    def _cols(self) -> dict[str, FloatArray]:
        """The trial's sample columns (views into the preallocated rows)."""
        return self._samples.views()

    @property
    def trial_duration_s(self) -> float:
        return float(self.reference.duration_s)

    def _tick(self) -> Tick:
        i = self._i
        ref = self.reference
        t = float(ref.t[i])
        q_true = self.data.qpos[self._qidx].copy()
        qd = self.data.qvel[self._didx].copy()
        q_meas = self.patient.measure(q_true)
        v = self._v[i]

        # PD on b and e in plain floats: the same IEEE operations, element by element, as
        # numpy's on two-element arrays, without their cost
        (kp_b, kp_e), (kd_b, kd_e) = self._kp.tolist(), self._kd.tolist()
        qd_ref = ref.qd[i]
        tau_b = kp_b * (float(v[_B]) - float(q_meas[_B])) + kd_b * (
            float(qd_ref[_B]) - float(qd[_B])
        )
        tau_e = kp_e * (float(v[_E]) - float(q_meas[_E])) + kd_e * (
            float(qd_ref[_E]) - float(qd[_E])
        )
        wanted = {
            "pw_deltoid_us": self.id_deltoid.inverse_recruitment_scalar(
                tau_b / self.id_deltoid.peak_torque_nm
            ),
            "pw_triceps_us": self.id_triceps.inverse_recruitment_scalar(
                -tau_e / self.id_triceps.peak_torque_nm
            ),
        }
        saturation: list[SafetyEvent] = []
        if self._label == "unassisted":
            wanted = {name: 0.0 for name in wanted}
        elif not self.supervisor.latched and (
            wanted["pw_deltoid_us"] >= self._pw_ceiling[0]
            or wanted["pw_triceps_us"] >= self._pw_ceiling[1]
        ):
            # the identified model asks for all the stimulation the limit allows (or more);
            # not counted once the supervisor has latched (an e-stop or a trip: nothing is
            # given, and the arm falling without FES is no saturation of the model)
            self._saturated += 1
            if self._saturated == 1:
                saturation.append(
                    SafetyEvent(
                        "saturation",
                        "the identified model asks for the largest pulse width allowed "
                        f"(deltoid {wanted['pw_deltoid_us']:.0f} us, triceps "
                        f"{wanted['pw_triceps_us']:.0f} us)",
                        t,
                    )
                )
        with self._lock:
            commands, events = self.supervisor.filter(wanted, t=t, joint_speeds=qd)
            if self.supervisor.latched:
                self._tripped = True
                self.deltoid.reset()
                self.triceps.reset()
                torque = np.zeros(2)
            else:
                torque = np.array(
                    [
                        self.deltoid.step(
                            commands["pw_deltoid_us"], CONTROL_PERIOD_S, q_true[_B], qd[_B]
                        ),
                        self.triceps.step(
                            commands["pw_triceps_us"], CONTROL_PERIOD_S, q_true[_E], -qd[_E]
                        ),
                    ]
                )
            self.data.ctrl[self._fes_ids] = torque
            self._applied_pw = dict(commands)

        # spastic stretch reflexes: shoulder extensors resist elevation (b up),
        # elbow flexors resist extension (e down)
        self.data.qfrc_applied[self._didx[_B]] = self.reflex["b"].step(qd[_B], CONTROL_PERIOD_S)
        self.data.qfrc_applied[self._didx[_E]] = -self.reflex["e"].step(-qd[_E], CONTROL_PERIOD_S)
        self.data.ctrl[self._vol_ids] = self._drive[i]

        # one row in sample_schema order: t, q_ref, q, qd, hand, ref, v, pw, tau
        self._samples.row(
            i,
            np.concatenate(
                (
                    (t,),
                    ref.q[i],
                    q_meas,
                    qd,
                    self.data.xpos[self._hand_id],
                    ref.hand[i],
                    (
                        v[_B],
                        v[_E],
                        commands["pw_deltoid_us"],
                        commands["pw_triceps_us"],
                        torque[0],
                        -torque[1],
                    ),
                )
            ),
        )

        mujoco.mj_step(self.model, self.data, nstep=self._nstep)
        mujoco.mj_kinematics(self.model, self.data)
        self._i += 1
        err_b = float(ref.q[i, _B] - q_meas[_B])
        err_e = float(ref.q[i, _E] - q_meas[_E])
        # the filter's dict and list are new on every call: no copies; the telemetry
        # frame is built when someone reads it
        return Tick(
            t,
            _PHASES[int(ref.phase[i])],
            float(np.hypot(err_b, err_e)),
            commands,
            [*self._take_events(), *saturation, *events],
            frame=lambda: {"error_b_rad": err_b, "error_e_rad": err_e},
        )

    def _learn(self, cols: dict[str, FloatArray], err: FloatArray) -> None:
        start, cpu_start = time.perf_counter(), time.process_time()
        if self.protocol.algorithm == "newton":
            loop = self.closed_loop_model()
            q = np.stack([cols[f"q_{j}"] for j in JOINT_NAMES], axis=1)
            qd = np.stack([cols[f"qd_{j}"] for j in JOINT_NAMES], axis=1)
            w = np.stack(
                [
                    self.id_deltoid.recruitment(cols["pw_deltoid_us"]),
                    self.id_triceps.recruitment(cols["pw_triceps_us"]),
                ],
                axis=1,
            )
            xs = loop.states_from_trial(q, qd, w)
            a, b = loop.linearize(xs, self._v[:, _BE])
            step = self.newton.solve((a, b, loop.C, loop.D), err[:, _BE])
            v_next = self._v.copy()
            v_next[:, _BE] += step.dv
            self.last_newton_inner_iterations = step.inner_iterations
        else:
            v_next = self.phase_lead.update(self._v, err)
        lo = self.assisted_reference.q - MAX_REFERENCE_SHIFT_RAD
        hi = self.assisted_reference.q + MAX_REFERENCE_SHIFT_RAD
        self._v = np.clip(v_next, lo, hi)
        self._trials_learned += 1
        self._last_update_s = time.perf_counter() - start
        self._last_update_cpu_s = time.process_time() - cpu_start

    def _end(self, plan: TrialPlan) -> TrialResult:
        cols = self._samples.columns()
        q_ref = np.stack([cols[f"q_ref_{j}"] for j in JOINT_NAMES], axis=1)
        q = np.stack([cols[f"q_{j}"] for j in JOINT_NAMES], axis=1)
        err = q_ref - q
        # paper 003 eq. (20), per joint
        joint_rms = {j: float(np.sqrt(np.mean(err[:, k] ** 2))) for k, j in enumerate(JOINT_NAMES)}
        rms = 0.5 * (joint_rms["b"] + joint_rms["e"])
        hand = np.stack([cols[f"hand_{ax}"] for ax in "xyz"], axis=1)
        ref_hand = np.stack([cols[f"ref_{ax}"] for ax in "xyz"], axis=1)
        distance = np.linalg.norm(hand - ref_hand, axis=1)
        hand_rms = float(np.sqrt(np.mean(distance**2)))
        score = float(100.0 * np.mean(np.clip(1.0 - distance / SCORE_ZERO_AT_M, 0.0, 1.0)))
        self._last_score = score
        pw_d, pw_t = cols["pw_deltoid_us"], cols["pw_triceps_us"]
        learned = not self._tripped and self._label == "assisted"
        if learned:
            self._learn(cols, err)
        share = self._voluntary_share(cols, q)
        if self.virtual_patient is not None and not self._tripped:
            self.recovery = self.recovery.after_trial(share)
        metrics = {
            "rms_error_b_rad": joint_rms["b"],
            "rms_error_e_rad": joint_rms["e"],
            "hand_rms_error_m": hand_rms,
            "final_hand_error_m": float(np.linalg.norm(hand[-1] - ref_hand[-1])),
            "score_percent": score,
            "mean_pulse_width_deltoid_us": float(np.mean(pw_d)),
            "mean_pulse_width_triceps_us": float(np.mean(pw_t)),
            "peak_pulse_width_us": float(max(np.max(pw_d), np.max(pw_t))),
            "mean_fes_torque_b_nm": float(np.mean(cols["tau_fes_b"])),
            "mean_fes_torque_e_nm": float(np.mean(cols["tau_fes_e"])),
            "ilc_updated": 1.0 if learned else 0.0,
            "ilc_update_s": self._last_update_s if learned else 0.0,
            "ilc_update_cpu_s": self._last_update_cpu_s if learned else 0.0,
            "voluntary_capacity": self.voluntary_capacity,
            "voluntary_share": share,
            "saturated_share": self._saturated / max(1, self._n),
            **self.identification_metrics,
        }
        return TrialResult(
            index=self._index,
            rms_error=float(rms),
            joint_rms_error=joint_rms,
            metrics=metrics,
            samples=cols,
            duration_s=float(self._n * CONTROL_PERIOD_S),
        )

    def _voluntary_share(self, cols: dict[str, FloatArray], q: FloatArray) -> float:
        """The patient's share of the b and e torque over the trial: voluntary / (voluntary + FES).

        The voluntary torque is the effort law's (drive - K q - D q') without the
        elbow tone, reconstructed from the recorded angles.
        """
        qd = np.stack([cols[f"qd_{j}"] for j in JOINT_NAMES], axis=1)
        effort = self._drive - self.patient.stiffness * q - self.patient.damping * qd
        tone = self.patient.impairment * self.patient.tone_stiffness_nm_per_rad
        effort[:, _E] -= tone * (self.patient.tone_rest_angle_rad - q[:, _E])
        vol = float(np.abs(effort[:, _BE]).sum())
        fes = float(np.abs(cols["tau_fes_b"]).sum() + np.abs(cols["tau_fes_e"]).sum())
        return float(min(1.0, max(0.0, vol / (vol + fes)))) if vol + fes > 0 else 0.0

    @property
    def recovery_state(self) -> dict[str, Any] | None:
        """A population patient's :class:`~sim.patient.RecoveryState` now (None otherwise)."""
        return self.recovery.as_dict() if self.virtual_patient is not None else None

    def _take_events(self) -> list[SafetyEvent]:
        """Construction events (identification failure), reported once with the first tick."""
        events, self._events = self._events, []
        return events

    # ---------------------------------------------------------------- safety
    def applied_commands(self) -> dict[str, float]:
        ctrl = self.data.ctrl
        return {
            **{k: float(v) for k, v in self._applied_pw.items()},
            "tau_fes_deltoid_nm": float(ctrl[self._fes_ids[0]]),
            "tau_fes_triceps_nm": float(ctrl[self._fes_ids[1]]),
        }

    def _zero_commands(self) -> None:
        self.data.ctrl[self._fes_ids] = 0.0
        self._applied_pw = {k: 0.0 for k in self._applied_pw}
        self.deltoid.reset()
        self.triceps.reset()

    # ---------------------------------------------------------------- memory
    def _get_memory(self) -> dict[str, FloatArray]:
        fatigue = [m.fatigue.fitness if m.fatigue else 1.0 for m in (self.deltoid, self.triceps)]
        return {
            "ilc_v": self._v.copy(),
            # the reference ``ilc_v`` was learned on: a later session's warm start checks it
            REFERENCE_PREFIX + self.trained_task: self.assisted_reference.q.copy(),
            "trials_learned": np.array([float(self._trials_learned)]),
            "muscle_fitness": np.array(fatigue, dtype=np.float64),
        }

    def _set_memory(self, state: dict[str, FloatArray]) -> None:
        v = np.asarray(state["ilc_v"], dtype=np.float64)
        if v.shape != self._v.shape:
            raise ValueError(f"ilc_v has shape {v.shape}, this protocol needs {self._v.shape}")
        self._v = v.copy()
        learned = state.get("trials_learned")
        self._trials_learned = int(np.asarray(learned).ravel()[0]) if learned is not None else 0
        fitness = state.get("muscle_fitness")
        if fitness is not None:
            for muscle, mu in zip((self.deltoid, self.triceps), np.ravel(fitness), strict=False):
                if muscle.fatigue is not None and 0.0 <= float(mu) <= 1.0:
                    muscle.fatigue.fitness = float(mu)

    def _warm_start_memory(self, state: dict[str, FloatArray]) -> list[str]:
        """The trained task's learned reference shift only: not the trial count or fatigue."""
        v, note = carried_input(
            self.trained_task, state, "ilc_v", self.assisted_reference.q, MAX_REFERENCE_SHIFT_RAD
        )
        if v is not None:
            self._v = v
        return [note]

    # ---------------------------------------------------------------- viewer
    def start_poses(self) -> list[BodyPose]:
        """Body poses of the start pose, for the patient's reset ghost (paper 003 Fig. 16)."""
        d = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, d, self.model.key("home").id)
        mujoco.mj_kinematics(self.model, d)
        return body_poses_of(self.model, d, self._body_ids)

    def reference_position(self) -> FloatArray:
        i = min(self._i, self._n - 1)
        return np.array(self.reference.hand[i], dtype=np.float64)

    def _pose_at(self, data: Any, samples: Mapping[str, FloatArray], i: int) -> None:
        """The stored ``q_*`` columns at sample ``i`` (forward kinematics only)."""
        for k, j in enumerate(JOINT_NAMES):
            data.qpos[self._qidx[k]] = samples[f"q_{j}"][i]
        mujoco.mj_kinematics(self.model, data)

    def hand_error_m(self) -> float:
        """Current distance from the hand centre to the reference sphere, m."""
        return float(np.linalg.norm(self.data.body("hand").xpos - self.reference_position()))

    def score_text(self) -> str | None:
        """The patient's error percentage score of the last trial (Fig. 16), or None."""
        if self._last_score is None:
            return None
        return f"Score {self._last_score:.0f} %"


def run_batch(
    protocol: Exo3dFesProtocol, arm: ArmAnthropometrics, seed: int = 0
) -> list[TrialResult]:
    """Run the whole session plan as fast as possible (no rest, no pacing)."""
    return run_plan(Exo3dFesStation(protocol, arm, seed))


KIND = StationKind(
    name="exo3d_fes",
    title="3-D reaching with FES of anterior deltoid and triceps (paper 003, 3-D)",
    protocol=Exo3dFesProtocol,
    factory=Exo3dFesStation,
    plan=plan,
    error_unit=Exo3dFesStation.error_unit,
    metrics=quantities(
        (
            "rms_error_b_rad",
            "rad",
            "RMS error, shoulder flexion (b)",
            "paper 003 eq. (20): RMS of q*_b - q_b over every sample of the trial",
        ),
        (
            "rms_error_e_rad",
            "rad",
            "RMS error, elbow (e)",
            "paper 003 eq. (20): RMS of q*_e - q_e over every sample of the trial",
        ),
        ("hand_rms_error_m", "m", "RMS hand error", "RMS distance of hand and sphere"),
        ("final_hand_error_m", "m", "Final hand error", "hand-to-sphere distance at the end"),
        (
            "score_percent",
            "%",
            "Score",
            "the patient's score: mean over samples of 1 - distance / 5 cm, clipped to 0-1",
        ),
        (
            "mean_pulse_width_deltoid_us",
            "us",
            "Mean pulse width, deltoid",
            "over every sample",
            "mean_pulse_width",
        ),
        (
            "mean_pulse_width_triceps_us",
            "us",
            "Mean pulse width, triceps",
            "over every sample",
            "mean_pulse_width",
        ),
        (
            "peak_pulse_width_us",
            "us",
            "Peak pulse width",
            "largest of either muscle",
            "peak_pulse_width",
        ),
        ("mean_fes_torque_b_nm", "Nm", "Mean FES torque, b", "stimulated torque on joint b"),
        ("mean_fes_torque_e_nm", "Nm", "Mean FES torque, e", "stimulated torque on joint e"),
        ("ilc_updated", "1", "ILC updated", "1 when the trial updated the ILC input"),
        ("ilc_update_s", "s", "ILC update time", "wall time of the ILC update"),
        ("ilc_update_cpu_s", "s", "ILC update CPU time", "CPU time of the ILC update"),
        ("voluntary_capacity", "1", "Voluntary capacity", "virtual patient's capacity, 0-1"),
        (
            "voluntary_share",
            "1",
            "Voluntary share",
            "patient's share of the b and e torque: voluntary / (voluntary + FES)",
        ),
        *(
            row
            for name in ("deltoid", "triceps")
            for row in (
                (
                    f"id_vaf_{name}_percent",
                    "%",
                    f"Identification VAF, {name}",
                    "variance of the isometric test's torque the fitted model accounts for",
                ),
                (
                    f"id_irc_error_{name}_percent",
                    "%",
                    f"Identification error, {name} recruitment",
                    "RMS over 0..limit of identified minus true steady torque, % of true peak",
                ),
                (
                    f"id_lad_error_{name}_percent",
                    "%",
                    f"Identification error, {name} activation",
                    "|identified / true LAD natural frequency - 1|",
                ),
            )
        ),
        (
            "saturated_share",
            "1",
            "Saturated share",
            "share of the trial's samples where the identified model asks for the largest "
            "pulse width allowed (the patient's limit or the model's saturation)",
        ),
        (
            "id_arm_gravity_error_percent",
            "%",
            "Identification error, arm gravity",
            "the two first moments of the identified arm against the true arm's, "
            "|difference| / |true|",
        ),
        (
            "id_arm_inertia_error_percent",
            "%",
            "Identification error, arm inertia",
            "RMS relative error of the arm's joint-space inertia on b and e at the home pose",
        ),
        (
            "id_arm_tone_error_nm_per_rad",
            "Nm/rad",
            "Identification error, elbow tone",
            "identified minus true relaxed elbow tone",
        ),
        (
            "id_arm_vaf_percent",
            "%",
            "Identification VAF, arm",
            "lower of the holds' and the excitation's torque variance the arm fit accounts for",
        ),
        (
            "id_failed",
            "1",
            "Identification failed",
            "1 when a muscle kept the nominal model or the arm the tables' one",
        ),
    ),
    commands=quantities(
        ("pw_deltoid_us", "us", "Deltoid pulse width"),
        ("pw_triceps_us", "us", "Triceps pulse width"),
    ),
    telemetry=quantities(
        ("error_b_rad", "rad", "Error, shoulder flexion (b)"),
        ("error_e_rad", "rad", "Error, elbow (e)"),
    ),
    samples=Exo3dFesStation.sample_schema,
    unassisted_tasks={
        task_key(t, f): f"{t.capitalize()}, {round(100 * f)} % reach" for t, f in UNASSISTED_TASKS
    },
    muscles=("deltoid", "triceps"),
)
