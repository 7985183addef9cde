"""Station ``exo3d_fes``: 5-DOF arm in an unweighing exoskeleton with FES (paper 003, 3-D).

Per control period (40 Hz, the stimulation pulse rate) the station

1. reads the joint angles (with resolver noise) from the plant of eq. (11);
2. runs PD feedback on joints b and e around the ILC-modified reference
   ``v_k`` (the serial arrangement of paper 003, Fig. 18: the ILC output is the
   reference of the feedback loop, so the learning acts on the closed loop
   ``P = CG / (1 + CG)``): ``tau* = K_p (v - q) + K_d (v' - q')``;
3. turns the desired torque into pulse width through the inverse recruitment
   curve of each muscle (anterior deltoid on b, triceps on e, which can only
   extend), lets the safety supervisor clip it to the patient's maximum, and
   drives the Hammerstein muscles;
4. sets the virtual patient's voluntary drive on all joints (its stiffness and
   damping act inside the physics, see ``sim.plants.arm5``) and advances the
   physics one period (``mj_step(..., nstep=10)``).

After each trial the phase-lead law (eq. 9) with the mask ``diag{0,1,0,0,1}``
updates ``v``: ``v_{k+1}(t) = v_k(t) + L e_k(t + lambda)``, ``e_k = q* - q_k``.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from sim.ilc import PhaseLead
from sim.muscle import HammersteinMuscle
from sim.patient import JOINT_NAMES, ArmAnthropometrics, VirtualPatient
from sim.plants.arm5 import (
    FES_ACTUATORS,
    VOLUNTARY_ACTUATORS,
    build_arm5,
    joint_dof_indices,
    joint_qpos_indices,
    set_voluntary_impedance,
)
from sim.protocol import Exo3dFesProtocol
from sim.safety import SafetyLimits, SafetySupervisor
from sim.station import BodyPose, FloatArray, SafetyEvent, Station, Tick, TrialResult
from sim.trajectories import reach_reference

__all__ = ["Exo3dFesStation", "run_batch"]

CONTROL_PERIOD_S = 0.025
#: Peak stimulated torques, Nm (defaults; paper 003 gives no figure).
DELTOID_PEAK_TORQUE_NM = 10.0
TRICEPS_PEAK_TORQUE_NM = 6.0
#: FES feedback gains on b and e (paper 003 planar: K_p = 10, K_d = 2).
FEEDBACK_KP = {"b": 10.0, "e": 10.0}  # Nm/rad
FEEDBACK_KD = {"b": 2.0, "e": 1.0}  # Nm s/rad
#: The ILC may shift the feedback reference at most this far from q*, rad (anti-windup).
MAX_REFERENCE_SHIFT_RAD = 1.0
ILC_MASK = (0.0, 1.0, 0.0, 0.0, 1.0)
#: Zero-phase Q-filter cut-off on the ILC error, Hz (stops the growth of ~1 Hz
#: components seen over 5+ trials without it).
ILC_CUTOFF_HZ = 0.5
_B, _E = 1, 4
_PHASES = ("wait", "move", "hold")


def _build_schema() -> dict[str, tuple[str, str]]:
    schema: dict[str, tuple[str, str]] = {"t": ("s", "time since trial start")}
    for j in JOINT_NAMES:
        schema[f"q_ref_{j}"] = ("rad", f"reference angle of joint {j} (q*)")
    for j in JOINT_NAMES:
        schema[f"q_{j}"] = ("rad", f"measured angle of joint {j}")
    for ax in "xyz":
        schema[f"hand_{ax}"] = ("m", f"hand centre {ax}, world frame")
    for ax in "xyz":
        schema[f"ref_{ax}"] = ("m", f"reference sphere {ax}, world frame")
    schema["ilc_v_b"] = ("rad", "ILC-modified feedback reference of joint b (v_k)")
    schema["ilc_v_e"] = ("rad", "ILC-modified feedback reference of joint e (v_k)")
    schema["pw_deltoid_us"] = ("us", "anterior deltoid pulse width applied")
    schema["pw_triceps_us"] = ("us", "triceps pulse width applied")
    schema["tau_fes_b"] = ("Nm", "stimulated torque on joint b (shoulder flexion +)")
    schema["tau_fes_e"] = ("Nm", "stimulated torque on joint e (negative = extension)")
    return schema


class Exo3dFesStation(Station):
    """The 3-D FES station with PD feedback and phase-lead ILC (paper 003).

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
    """

    kind = "exo3d_fes"
    control_period_s = CONTROL_PERIOD_S
    error_unit = "rad"
    sample_schema = _build_schema()

    def __init__(self, protocol: Exo3dFesProtocol, arm: ArmAnthropometrics, seed: int = 0) -> None:
        if not seed >= 0:
            raise ValueError(f"seed must be >= 0, got {seed!r}")
        self.protocol = protocol
        self.arm = arm
        self.model = build_arm5(arm, protocol.support_fraction)
        self.data = mujoco.MjData(self.model)
        self._qidx = joint_qpos_indices(self.model)
        self._didx = joint_dof_indices(self.model)
        self._fes_ids = np.array([self.model.actuator(n).id for n in FES_ACTUATORS])
        self._vol_ids = np.array([self.model.actuator(n).id for n in VOLUNTARY_ACTUATORS])
        self._body_ids = list(range(1, self.model.nbody))
        self._arm_body_ids = [self.model.body(n).id for n in ("upper_arm", "forearm", "hand")]
        self._nstep = max(1, round(CONTROL_PERIOD_S / self.model.opt.timestep))
        self.reference = reach_reference(
            self.model,
            task=protocol.task,
            reach_fraction=protocol.reach_fraction,
            movement_s=protocol.movement_s,
            padding_s=protocol.padding_s,
            control_period_s=CONTROL_PERIOD_S,
        )
        entropy = np.random.SeedSequence([int(seed), int(protocol.seed)])
        self.patient = VirtualPatient(
            protocol.impairment, int(entropy.generate_state(1)[0]), trial_variation=0.1
        )
        self.deltoid = HammersteinMuscle(DELTOID_PEAK_TORQUE_NM)
        self.triceps = HammersteinMuscle(TRICEPS_PEAK_TORQUE_NM)
        self.supervisor = SafetySupervisor(
            SafetyLimits(max_pulse_width_us=protocol.max_pulse_width_us)
        )
        self.ilc = PhaseLead(
            protocol.ilc_gain,
            protocol.ilc_lead_samples,
            mask=ILC_MASK,
            cutoff_hz=ILC_CUTOFF_HZ,
            sample_rate_hz=1.0 / CONTROL_PERIOD_S,
        )
        self._v = self.reference.q.copy()
        self._vd = self._rate(self._v)
        self._trials_learned = 0
        self._lock = threading.Lock()
        self._applied_pw = {"pw_deltoid_us": 0.0, "pw_triceps_us": 0.0}
        self._n = self.reference.t.shape[0]
        self._i = 0
        self._index = -1
        self._active = False
        self._tripped = False
        self._cols: dict[str, FloatArray] = {}
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        mujoco.mj_forward(self.model, self.data)

    # ----------------------------------------------------------------- helpers
    def _rate(self, v: FloatArray) -> FloatArray:
        return np.asarray(np.gradient(v, CONTROL_PERIOD_S, axis=0), dtype=np.float64)

    def _gravity_load(self) -> FloatArray:
        """Gravity load G_u(q) of eq. (11) at joints a..e, Nm (the torque that holds the arm)."""
        jac = np.zeros((3, self.model.nv))
        load = np.zeros(self.model.nv)
        g = -self.model.opt.gravity
        for bid in self._arm_body_ids:
            mujoco.mj_jacBodyCom(self.model, self.data, jac, None, bid)
            load += self.model.body_mass[bid] * (jac.T @ g)
        return np.asarray(load[self._didx], dtype=np.float64)

    # ---------------------------------------------------------------- trials
    def begin_trial(self, index: int) -> None:
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        mujoco.mj_forward(self.model, self.data)
        self.deltoid.reset()
        self.triceps.reset()
        self.patient.begin_trial(index)
        set_voluntary_impedance(self.model, self.patient.stiffness, self.patient.damping)
        self._cols = {name: np.zeros(self._n) for name in self.sample_schema}
        self._i = 0
        self._index = int(index)
        self._active = True
        self._tripped = self.supervisor.latched

    @property
    def trial_finished(self) -> bool:
        return self._active and self._i >= self._n

    @property
    def trial_duration_s(self) -> float:
        return float(self.reference.duration_s)

    def tick(self) -> Tick:
        if not self._active:
            raise RuntimeError("tick() before begin_trial()")
        if self._i >= self._n:
            raise RuntimeError("trial already finished")
        i = self._i
        ref = self.reference
        t = float(ref.t[i])
        q_true = self.data.qpos[self._qidx].copy()
        qd = self.data.qvel[self._didx].copy()
        q_meas = self.patient.measure(q_true)
        v, vd = self._v[i], self._vd[i]

        tau_b = FEEDBACK_KP["b"] * (v[_B] - q_meas[_B]) + FEEDBACK_KD["b"] * (vd[_B] - qd[_B])
        tau_e = FEEDBACK_KP["e"] * (v[_E] - q_meas[_E]) + FEEDBACK_KD["e"] * (vd[_E] - qd[_E])
        wanted = {
            "pw_deltoid_us": float(
                self.deltoid.inverse_recruitment(tau_b / self.deltoid.peak_torque_nm)
            ),
            "pw_triceps_us": float(
                self.triceps.inverse_recruitment(-tau_e / self.triceps.peak_torque_nm)
            ),
        }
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
                        self.deltoid.step(commands["pw_deltoid_us"], CONTROL_PERIOD_S),
                        self.triceps.step(commands["pw_triceps_us"], CONTROL_PERIOD_S),
                    ]
                )
            self.data.ctrl[self._fes_ids] = torque
            self._applied_pw = dict(commands)

        residual = (1.0 - self.protocol.support_fraction) * self._gravity_load()
        self.data.ctrl[self._vol_ids] = self.patient.drive(ref.q[i], ref.qd[i], residual)

        cols = self._cols
        cols["t"][i] = t
        for k, j in enumerate(JOINT_NAMES):
            cols[f"q_ref_{j}"][i] = ref.q[i, k]
            cols[f"q_{j}"][i] = q_meas[k]
        hand = self.data.body("hand").xpos
        for k, ax in enumerate("xyz"):
            cols[f"hand_{ax}"][i] = hand[k]
            cols[f"ref_{ax}"][i] = ref.hand[i, k]
        cols["ilc_v_b"][i] = v[_B]
        cols["ilc_v_e"][i] = v[_E]
        cols["pw_deltoid_us"][i] = commands["pw_deltoid_us"]
        cols["pw_triceps_us"][i] = commands["pw_triceps_us"]
        cols["tau_fes_b"][i] = torque[0]
        cols["tau_fes_e"][i] = -torque[1]

        mujoco.mj_step(self.model, self.data, nstep=self._nstep)
        mujoco.mj_forward(self.model, self.data)
        self._i += 1
        err = float(np.hypot(ref.q[i, _B] - q_meas[_B], ref.q[i, _E] - q_meas[_E]))
        return Tick(
            t=t,
            phase=_PHASES[int(ref.phase[i])],
            error=err,
            commands=dict(commands),
            events=list(events),
        )

    def end_trial(self) -> TrialResult:
        if not self.trial_finished:
            raise RuntimeError("end_trial() before the trial finished")
        self._active = False
        cols = {k: v.copy() for k, v in self._cols.items()}
        q_ref = np.stack([cols[f"q_ref_{j}"] for j in JOINT_NAMES], axis=1)
        q = np.stack([cols[f"q_{j}"] for j in JOINT_NAMES], axis=1)
        err = q_ref - q
        joint_rms = {j: float(np.sqrt(np.mean(err[:, k] ** 2))) for k, j in enumerate(JOINT_NAMES)}
        rms = 0.5 * (joint_rms["b"] + joint_rms["e"])  # paper 003 eq. (20), mean of b and e
        hand = np.stack([cols[f"hand_{ax}"] for ax in "xyz"], axis=1)
        ref_hand = np.stack([cols[f"ref_{ax}"] for ax in "xyz"], axis=1)
        hand_rms = float(np.sqrt(np.mean(np.sum((hand - ref_hand) ** 2, axis=1))))
        pw_d, pw_t = cols["pw_deltoid_us"], cols["pw_triceps_us"]
        learned = not self._tripped
        if learned:
            v_next = self.ilc.update(self._v, err)
            lo = self.reference.q - MAX_REFERENCE_SHIFT_RAD
            hi = self.reference.q + MAX_REFERENCE_SHIFT_RAD
            self._v = np.clip(v_next, lo, hi)
            self._vd = self._rate(self._v)
            self._trials_learned += 1
        metrics = {
            "rms_error_b_rad": joint_rms["b"],
            "rms_error_e_rad": joint_rms["e"],
            "hand_rms_error_m": hand_rms,
            "final_hand_error_m": float(np.linalg.norm(hand[-1] - ref_hand[-1])),
            "mean_pulse_width_deltoid_us": float(np.mean(pw_d)),
            "mean_pulse_width_triceps_us": float(np.mean(pw_t)),
            "peak_pulse_width_us": float(max(np.max(pw_d), np.max(pw_t))),
            "mean_fes_torque_b_nm": float(np.mean(cols["tau_fes_b"])),
            "mean_fes_torque_e_nm": float(np.mean(cols["tau_fes_e"])),
            "ilc_updated": 1.0 if learned else 0.0,
        }
        return TrialResult(
            index=self._index,
            rms_error=float(rms),
            joint_rms_error=joint_rms,
            metrics=metrics,
            samples=cols,
            duration_s=float(self._n * CONTROL_PERIOD_S),
        )

    def abort_trial(self) -> None:
        self._active = False
        self._i = 0
        with self._lock:
            self.data.ctrl[self._fes_ids] = 0.0
            self._applied_pw = {k: 0.0 for k in self._applied_pw}
        self.deltoid.reset()
        self.triceps.reset()

    # ---------------------------------------------------------------- safety
    def estop(self) -> None:
        with self._lock:
            t = float(self._i * CONTROL_PERIOD_S)
            self.supervisor.estop(t)
            self.data.ctrl[self._fes_ids] = 0.0
            self._applied_pw = {k: 0.0 for k in self._applied_pw}
            self.deltoid.reset()
            self.triceps.reset()
            self._tripped = self._tripped or self._active

    def reset_estop(self) -> None:
        self.supervisor.reset()

    @property
    def estopped(self) -> bool:
        return self.supervisor.latched

    def commands_zeroed(self) -> bool:
        with self._lock:
            return bool(
                np.all(self.data.ctrl[self._fes_ids] == 0.0)
                and all(v == 0.0 for v in self._applied_pw.values())
            )

    # ---------------------------------------------------------------- memory
    def get_state(self) -> dict[str, FloatArray]:
        return {
            "ilc_v": self._v.copy(),
            "trials_learned": np.array([float(self._trials_learned)]),
        }

    def set_state(self, state: dict[str, FloatArray]) -> None:
        v = np.asarray(state["ilc_v"], dtype=np.float64)
        if v.shape != self._v.shape:
            raise ValueError(f"ilc_v has shape {v.shape}, this protocol needs {self._v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("ilc_v must be finite")
        self._v = v.copy()
        self._vd = self._rate(self._v)
        learned = state.get("trials_learned")
        self._trials_learned = int(np.asarray(learned).ravel()[0]) if learned is not None else 0

    # ---------------------------------------------------------------- viewer
    def body_poses(self) -> list[BodyPose]:
        return [
            BodyPose(
                name=self.model.body(b).name,
                position=np.array(self.data.xpos[b], dtype=np.float64),
                wxyz=np.array(self.data.xquat[b], dtype=np.float64),
            )
            for b in self._body_ids
        ]

    def reference_position(self) -> FloatArray:
        i = min(self._i, self._n - 1)
        return np.array(self.reference.hand[i], dtype=np.float64)

    def pose_from_samples(self, samples: dict[str, FloatArray], i: int) -> list[BodyPose]:
        """Poses from the stored ``q_*`` columns at sample ``i`` (forward kinematics only)."""
        for k, j in enumerate(JOINT_NAMES):
            self.data.qpos[self._qidx[k]] = samples[f"q_{j}"][i]
        mujoco.mj_kinematics(self.model, self.data)
        return self.body_poses()

    def hand_error_m(self) -> float:
        """Current distance from the hand centre to the reference sphere, m."""
        return float(np.linalg.norm(self.data.body("hand").xpos - self.reference_position()))


def run_trial(station: Station, index: int) -> tuple[TrialResult, list[SafetyEvent]]:
    """Run one trial as the session process does; return it and its safety events."""
    station.begin_trial(index)
    events: list[SafetyEvent] = []
    while not station.trial_finished:
        events.extend(station.tick().events)
    return station.end_trial(), events


def run_batch(
    protocol: Exo3dFesProtocol, arm: ArmAnthropometrics, seed: int = 0
) -> list[TrialResult]:
    """Run every trial of ``protocol`` as fast as possible (no rest, no pacing)."""
    station = Exo3dFesStation(protocol, arm, seed)
    return [run_trial(station, k)[0] for k in range(protocol.trials)]
