"""The planar arm of paper 003 (eqs. (3)-(4), Fig. 7) on a shoulder-assisting robot.

Built with :class:`mujoco.MjSpec` from the patient's anthropometrics. The arm
moves in the horizontal plane (table height :data:`TABLE_HEIGHT_M`), shoulder
(glenohumeral centre) at the origin of that plane; world x to the patient's
right, y forward, z up. Two hinges about z:

``shoulder``  absolute angle of the upper arm from the x axis, rad
              (paper 003's :math:`\\vartheta_u`).
``elbow``     elbow flexion, 0 = straight, positive flexes; the triceps
              extends it (negative torque).

The upper arm is taken horizontal (elevation :math:`\\bar\\gamma = 0`), so the
moment factor of eq. (4) is :math:`\\sigma = 1` and the elbow angle is the
forearm angle relative to the upper arm. The robot's impedance (eqs. (1), (6))
is realized at the joints: about the shoulder a spring-damper towards the
reference :math:`\\hat\\vartheta_u` (``K_u``, ``B_u``) plus inertia ``M_u``
(armature); about the forearm only damping :math:`B_f = 5.78` Nm/(rad/s) and
inertia :math:`M_f = 0.29` Nm/(rad/s^2) (joint damping and armature), so the
robot helps the shoulder only and FES drives the elbow. With the shoulder
following its reference the elbow dynamics are those of eq. (8):
:math:`(I_f + M_f)\\ddot\\vartheta + B_f \\dot\\vartheta = \\tau`.

Two mocap bodies draw the robot (a two-link arm from :data:`ROBOT_BASE` to the
hand); they carry no dynamics.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import numpy.typing as npt

from sim.patient import FOREARM_GYRATION_FRACTION, HAND_GYRATION_FRACTION, ArmAnthropometrics

__all__ = [
    "ELBOW_RANGE_RAD",
    "ROBOT_B_F",
    "ROBOT_M_F",
    "TABLE_HEIGHT_M",
    "PlanarArmKinematics",
    "build_planar_arm",
    "forearm_inertia",
]

FloatArray = npt.NDArray[np.float64]

TABLE_HEIGHT_M = 0.8
TIMESTEP_S = 0.005  # 5 physics steps per 40 Hz control period
#: Robot end-effector dynamics about the forearm (paper 003).
ROBOT_B_F = 5.78  # Nm/(rad/s)
ROBOT_M_F = 0.29  # Nm/(rad/s^2)
#: Shoulder assistance impedance (defaults; paper 003 gives no figures).
ROBOT_K_U = 150.0  # Nm/rad
ROBOT_B_U = 12.0  # Nm/(rad/s)
ROBOT_M_U = 0.1  # Nm/(rad/s^2)
ELBOW_RANGE_RAD = (0.0, 2.27)  # 0-130 deg
SHOULDER_RANGE_RAD = (-0.5, 3.5)
ROBOT_BASE = (0.55, 0.25)
ROBOT_LINKS_M = (0.45, 0.45)
FES_TORQUE_LIMIT_NM = 20.0
PATIENT_TORQUE_LIMIT_NM = 30.0


def forearm_inertia(arm: ArmAnthropometrics) -> float:
    """:math:`I_f`: forearm and hand about the elbow axis, kg m^2 (Winter / de Leva)."""
    lf = arm.forearm_length_m
    i_fore = arm.forearm_mass_kg * ((FOREARM_GYRATION_FRACTION * lf) ** 2 + arm.forearm_com_m**2)
    d_hand = lf + arm.hand_centre_m
    i_hand = arm.hand_mass_kg * ((HAND_GYRATION_FRACTION * arm.hand_length_m) ** 2 + d_hand**2)
    return float(i_fore + i_hand)


class PlanarArmKinematics:
    """Forward and inverse kinematics of the planar arm (shoulder at the origin).

    ``l_u`` is the upper arm, ``l_f`` the forearm plus the distance to the hand
    centre (the tracked point), so the arm length is ``l_u + l_f``.
    """

    def __init__(self, arm: ArmAnthropometrics) -> None:
        self.l_u = float(arm.upper_arm_length_m)
        self.l_f = float(arm.forearm_length_m + arm.hand_centre_m)

    @property
    def length_m(self) -> float:
        return self.l_u + self.l_f

    def hand(self, shoulder: npt.ArrayLike, elbow: npt.ArrayLike) -> FloatArray:
        """Hand centre (x, y) in the plane, m; vectorized over the angles."""
        s = np.asarray(shoulder, dtype=np.float64)
        e = np.asarray(elbow, dtype=np.float64)
        x = self.l_u * np.cos(s) + self.l_f * np.cos(s + e)
        y = self.l_u * np.sin(s) + self.l_f * np.sin(s + e)
        return np.stack([x, y], axis=-1)

    def hand_xy(self, shoulder: float, elbow: float) -> tuple[float, float]:
        """Scalar :meth:`hand` (the control loop's fast path)."""
        return (
            self.l_u * math.cos(shoulder) + self.l_f * math.cos(shoulder + elbow),
            self.l_u * math.sin(shoulder) + self.l_f * math.sin(shoulder + elbow),
        )

    def inverse(self, xy: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(shoulder, elbow) angles with the elbow lateral, for hand points ``(..., 2)``."""
        p = np.asarray(xy, dtype=np.float64)
        r2 = np.sum(p * p, axis=-1)
        c = np.clip((r2 - self.l_u**2 - self.l_f**2) / (2 * self.l_u * self.l_f), -1.0, 1.0)
        elbow = np.arccos(c)
        beta = np.arctan2(p[..., 1], p[..., 0])
        shoulder = beta - np.arctan2(self.l_f * np.sin(elbow), self.l_u + self.l_f * np.cos(elbow))
        return shoulder, elbow

    def shoulder_on_line(
        self, elbow: float, elbow_rate: float, line_angle_rad: float
    ) -> tuple[float, float]:
        """Shoulder angle (and its rate) that puts the hand on a line through the shoulder.

        Paper 003, eq. (6): the robot's shoulder reference :math:`\\hat\\vartheta_u` is
        set by :math:`\\hat x`, "the point of intersection of the reference path and
        a line extending along the forearm": a pull along the forearm has no moment
        about the elbow, so the robot assists the upper arm only and brings the hand
        onto the path at whatever radius the current elbow flexion gives; FES moves
        it along the path. For the radial reference lines of the planar task, at
        ``elbow`` flexion the hand lies on the line at direction ``line_angle_rad``
        (from the x axis) when the shoulder is at the returned angle. The rate
        follows from ``elbow_rate``.
        """
        lu, lf = self.l_u, self.l_f
        c, s = math.cos(elbow), math.sin(elbow)
        r2 = lu * lu + lf * lf + 2.0 * lu * lf * c
        shoulder = line_angle_rad - math.atan2(lf * s, lu + lf * c)
        rate = -lf * (lf + lu * c) / r2 * elbow_rate
        return shoulder, rate


def robot_links(hand_xy: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Elbow point of the display robot (base :data:`ROBOT_BASE`) reaching ``hand_xy``."""
    base = np.array(ROBOT_BASE)
    p = np.asarray(hand_xy, dtype=np.float64) - base
    l1, l2 = ROBOT_LINKS_M
    r = float(np.clip(np.linalg.norm(p), 1e-6, l1 + l2 - 1e-6))
    c = (r * r - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    q2 = math.acos(max(-1.0, min(1.0, c)))
    q1 = math.atan2(p[1], p[0]) + math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    joint = base + l1 * np.array([math.cos(q1), math.sin(q1)])
    return base, joint


def _capsule(
    body: mujoco.MjsBody, name: str, length: float, radius: float, rgba: list[float]
) -> None:
    geom = body.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    geom.fromto = [0.0, 0.0, 0.0, length, 0.0, 0.0]
    geom.size = [radius, 0.0, 0.0]
    geom.contype = 0
    geom.conaffinity = 0
    geom.rgba = rgba


def build_planar_arm(
    arm: ArmAnthropometrics,
    *,
    shoulder_stiffness: float = ROBOT_K_U,
    shoulder_damping: float = ROBOT_B_U,
) -> mujoco.MjModel:
    """Compile the planar arm and robot of paper 003 for one patient.

    Returns
    -------
    mujoco.MjModel
        Bodies ``upper_arm``, ``forearm``, ``hand`` (origin at the hand centre),
        mocap ``robot_link1``, ``robot_link2``; joints ``shoulder``, ``elbow``;
        actuators ``robot_shoulder`` (position servo: ctrl is
        :math:`\\hat\\vartheta_u`, K_u, B_u), ``fes_triceps`` (ctrl = triceps torque
        >= 0, extends the elbow), ``patient_elbow`` (voluntary, reflex and passive
        torque on the elbow, flexion +), ``patient_shoulder``; keyframe ``home``.
    """
    if not (shoulder_stiffness >= 0 and shoulder_damping >= 0):
        raise ValueError("shoulder stiffness and damping must be >= 0")
    kin = PlanarArmKinematics(arm)
    spec = mujoco.MjSpec()
    spec.modelname = "planar_arm"
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81]  # acts normal to the plane: no joint torque
    world = spec.worldbody
    light = world.add_light()
    light.pos = [0.0, 0.0, 3.0]

    table = world.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    table.fromto = [-0.3, 0.0, TABLE_HEIGHT_M - 0.06, 0.8, 0.0, TABLE_HEIGHT_M - 0.06]
    table.size = [0.015, 0.0, 0.0]
    table.contype = 0
    table.conaffinity = 0
    table.rgba = [0.6, 0.6, 0.6, 1.0]

    lu = arm.upper_arm_length_m
    upper = world.add_body()
    upper.name = "upper_arm"
    upper.pos = [0.0, 0.0, TABLE_HEIGHT_M]
    upper.explicitinertial = True
    upper.mass = arm.upper_arm_mass_kg
    upper.ipos = [arm.upper_arm_com_m, 0.0, 0.0]
    it = upper.mass * (0.322 * lu) ** 2
    upper.inertia = [0.1 * it, it, it]
    joint = upper.add_joint()
    joint.name = "shoulder"
    joint.type = mujoco.mjtJoint.mjJNT_HINGE
    joint.axis = [0.0, 0.0, 1.0]
    joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    joint.range = list(SHOULDER_RANGE_RAD)
    joint.armature = ROBOT_M_U
    _capsule(upper, "upper_arm_geom", lu, 0.045, [0.85, 0.7, 0.6, 1.0])

    fore = upper.add_body()
    fore.name = "forearm"
    fore.pos = [lu, 0.0, 0.0]
    fore.explicitinertial = True
    fore.mass = arm.forearm_mass_kg + arm.hand_mass_kg
    # inertia about the elbow equals forearm_inertia(arm): COM term + transverse part
    com = (
        arm.forearm_mass_kg * arm.forearm_com_m
        + arm.hand_mass_kg * (arm.forearm_length_m + arm.hand_centre_m)
    ) / fore.mass
    fore.ipos = [com, 0.0, 0.0]
    i_z = max(1e-6, forearm_inertia(arm) - fore.mass * com**2)
    fore.inertia = [0.1 * i_z, i_z, i_z]
    ej = fore.add_joint()
    ej.name = "elbow"
    ej.type = mujoco.mjtJoint.mjJNT_HINGE
    ej.axis = [0.0, 0.0, 1.0]
    ej.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    ej.range = list(ELBOW_RANGE_RAD)
    ej.damping = [ROBOT_B_F, 0.0, 0.0]
    ej.armature = ROBOT_M_F
    _capsule(fore, "forearm_geom", arm.forearm_length_m, 0.035, [0.85, 0.7, 0.6, 1.0])

    hand = fore.add_body()
    hand.name = "hand"
    hand.pos = [kin.l_f, 0.0, 0.0]
    sphere = hand.add_geom()
    sphere.name = "hand_geom"
    sphere.type = mujoco.mjtGeom.mjGEOM_SPHERE
    sphere.size = [0.25 * arm.hand_length_m, 0.0, 0.0]
    sphere.mass = 1e-6
    sphere.contype = 0
    sphere.conaffinity = 0
    sphere.rgba = [0.9, 0.75, 0.65, 1.0]

    for name, length in zip(("robot_link1", "robot_link2"), ROBOT_LINKS_M, strict=True):
        link = world.add_body()
        link.name = name
        link.mocap = True
        link.pos = [ROBOT_BASE[0], ROBOT_BASE[1], TABLE_HEIGHT_M + 0.08]
        _capsule(link, f"{name}_geom", length, 0.025, [0.35, 0.4, 0.5, 1.0])

    servo = spec.add_actuator()
    servo.name = "robot_shoulder"
    servo.target = "shoulder"
    servo.trntype = mujoco.mjtTrn.mjTRN_JOINT
    servo.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    servo.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    servo.gainprm[0] = shoulder_stiffness
    servo.biasprm[0] = 0.0
    servo.biasprm[1] = -shoulder_stiffness
    servo.biasprm[2] = -shoulder_damping
    servo.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    servo.ctrlrange = list(SHOULDER_RANGE_RAD)
    servo.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    servo.forcerange = [-30.0, 30.0]
    for name, target, gear, lo, hi in (
        ("fes_triceps", "elbow", -1.0, 0.0, FES_TORQUE_LIMIT_NM),
        ("patient_elbow", "elbow", 1.0, -PATIENT_TORQUE_LIMIT_NM, PATIENT_TORQUE_LIMIT_NM),
        ("patient_shoulder", "shoulder", 1.0, -PATIENT_TORQUE_LIMIT_NM, PATIENT_TORQUE_LIMIT_NM),
    ):
        act = spec.add_actuator()
        act.name = name
        act.target = target
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [gear, 0.0, 0.0, 0.0, 0.0, 0.0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [lo, hi]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [min(lo, -hi), hi]

    key = spec.add_key()
    key.name = "home"
    s0, e0 = kin.inverse(np.array([0.0, 0.55 * kin.length_m]))
    key.qpos = [float(s0), float(e0)]
    key.ctrl = [float(s0), 0.0, 0.0, 0.0]
    return spec.compile()
