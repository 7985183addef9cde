"""The five-bar planar rehabilitation robot of paper 001 (Ju et al. 2005, Fig. 1(b)).

A parallel five-bar linkage (Asada and Youcef-Toumi's direct-drive arm) with
both motors at the base, built with :class:`mujoco.MjSpec`. In the robot's plane
(``x`` to the subject's right, ``y`` from the subject's chest towards the robot,
``z`` up; the plane at height :data:`PLANE_Z`):

* link 1 (length ``l1``) turns with motor 1 at angle ``theta1`` from ``x``;
* link 2 (the short crank, ``l2``) turns with motor 2 at ``theta2``;
* link 3 (``l1``) runs from the tip of link 2 parallel to link 1;
* link 4 is pinned at the tip of link 1, points along ``theta2 + pi`` and
  carries the end point ``l4`` from that pin; its short end (``l2`` behind
  the pin) closes the parallelogram with link 3. The closure is a MuJoCo
  ``connect`` equality between two sites.

End point: ``p = l1 u(theta1) + l4 u(theta2 + pi)``, Jacobian eq. (6). With the
masses chosen so that eq. (1) holds, ``(m4 / m3) (lg4 / lg3) = l2 / l1``, the
inertia matrix in ``(theta1, theta2)`` is diagonal (eq. 2): see
:func:`joint_inertia`. The wrist clamp is a body fixed to link 4 at the end
point with a force/torque sensor (site ``ft_site``) between them, as in the
paper's robot (sensor between the wrist-fixing part and link 4).

Both motors drive through a 50:1 gear, 96 Nm at the joint (paper 001); joint
friction is viscous plus Coulomb (eq. 4): MuJoCo joint ``damping`` = ``b_f`` and
``frictionloss`` = ``tau_c``.

The subject's planar arm (shoulder and elbow hinges about ``z``, lengths from
:class:`sim.patient.ArmAnthropometrics`) is attached at the wrist to the clamp
by a second ``connect`` equality (the clamp lets the wrist turn freely). Its
passive stiffness and damping are joint springs and dampers; voluntary torque
and spasticity enter through the motors ``arm_shoulder`` and ``arm_elbow``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

from sim.patient import ArmAnthropometrics

__all__ = [
    "GEAR_RATIO",
    "MAX_JOINT_TORQUE_NM",
    "FiveBarParams",
    "SubjectParams",
    "arm_inverse_kinematics",
    "build_five_bar",
    "forward_kinematics",
    "friction_torque",
    "inverse_kinematics",
    "jacobian",
    "joint_inertia",
    "set_pose",
]

FloatArray = npt.NDArray[np.float64]

GEAR_RATIO = 50.0
#: Maximal joint torque after the gear (paper 001: 96 Nm after 50:1).
MAX_JOINT_TORQUE_NM = 96.0
MOTOR_TORQUE_LIMIT_NM = MAX_JOINT_TORQUE_NM / GEAR_RATIO
PLANE_Z = 0.9
TIMESTEP_S = 0.004
#: Constraint time constant, s (stiff closure, >= 2 timesteps).
EQUALITY_SOLREF = (0.008, 1.0)


@dataclass(frozen=True)
class FiveBarParams:
    """Geometry, masses and friction of the robot (*defaults*; paper 001 gives none).

    Parameters
    ----------
    l1, l2, l4 : float
        Link 1 (and 3), link 2 (crank) and end-point arm of link 4, m.
    m1, m2, m3, m4 : float
        Link masses, kg. ``m4`` is set by :meth:`decoupled` to satisfy eq. (1).
    lg3, lg4 : float
        Distance of link 3's centre of mass from its pin on link 2 and of link
        4's (with the clamp) from its pin on link 1, towards the end point, m.
    clamp_mass : float
        Wrist clamp and sensor on link 4 at the end point, kg.
    armature : float
        Reflected motor rotor inertia at each motor joint, kg m^2.
    b_f, tau_c : float
        Viscous (Nm s/rad) and Coulomb (Nm) joint friction, eq. (4).
    """

    l1: float = 0.45
    l2: float = 0.15
    l4: float = 0.45
    m1: float = 1.5
    m2: float = 0.6
    m3: float = 1.2
    m4: float = 1.0
    lg3: float = 0.225
    lg4: float = 0.09
    clamp_mass: float = 0.1
    armature: float = 0.08
    b_f: float = 0.5
    tau_c: float = 0.8

    def __post_init__(self) -> None:
        for name in ("l1", "l2", "l4", "m1", "m2", "m3", "m4", "lg3", "clamp_mass"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("armature", "b_f", "tau_c"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")

    @property
    def link4_own_com(self) -> float:
        """COM of link 4 alone (without the clamp) from its pin, m."""
        return (self.m4 * self.lg4 - self.clamp_mass * self.l4) / (self.m4 - self.clamp_mass)

    def decoupling_residual(self) -> float:
        """``(m4 / m3)(lg4 / lg3) - l2 / l1``: zero when eq. (1) holds."""
        return (self.m4 / self.m3) * (self.lg4 / self.lg3) - self.l2 / self.l1


@dataclass(frozen=True)
class SubjectParams:
    """Passive properties of the subject's planar arm (*defaults*).

    Parameters
    ----------
    stiffness : float
        Passive joint stiffness about the rest posture, Nm/rad.
    damping : float
        Passive joint damping, Nm s/rad (myoElbow: 0.5).
    rest_angles : tuple of float
        Shoulder and elbow angles the passive springs pull towards, rad.
    """

    stiffness: float = 2.0
    damping: float = 0.5
    rest_angles: tuple[float, float] = (1.9, 1.6)

    def __post_init__(self) -> None:
        if not self.stiffness >= 0 or not self.damping >= 0:
            raise ValueError("stiffness and damping must be >= 0")


def friction_torque(qd: npt.ArrayLike, b_f: float, tau_c: float) -> FloatArray:
    """Joint friction of eq. (4): ``b_f qd + tau_c sign(qd)`` (zero Coulomb part at rest)."""
    v = np.asarray(qd, dtype=np.float64)
    return np.asarray(b_f * v + tau_c * np.sign(v), dtype=np.float64)


def forward_kinematics(theta1: float, theta2: float, p: FiveBarParams) -> FloatArray:
    """End point ``(x, y)`` in the robot plane, m."""
    return np.array(
        [
            p.l1 * math.cos(theta1) - p.l4 * math.cos(theta2),
            p.l1 * math.sin(theta1) - p.l4 * math.sin(theta2),
        ]
    )


def jacobian(theta1: float, theta2: float, p: FiveBarParams) -> FloatArray:
    """End-point Jacobian ``d(x, y) / d(theta1, theta2)`` of eq. (6)."""
    return np.array(
        [
            [-p.l1 * math.sin(theta1), -p.l4 * math.sin(theta2 + math.pi)],
            [p.l1 * math.cos(theta1), p.l4 * math.cos(theta2 + math.pi)],
        ]
    )


def inverse_kinematics(point: npt.ArrayLike, p: FiveBarParams) -> tuple[float, float]:
    """Motor angles ``(theta1, theta2)`` placing the end point at ``point``.

    Takes the branch with link 1 to the left of the base-to-point line (the
    robot's elbow on the subject's left), the one used by the station.
    """
    x, y = (float(v) for v in np.asarray(point, dtype=np.float64))
    r = math.hypot(x, y)
    if not abs(p.l1 - p.l4) < r < p.l1 + p.l4:
        raise ValueError(f"point ({x:.3f}, {y:.3f}) is out of the robot's reach")
    alpha = math.atan2(y, x)
    beta = math.acos((p.l1**2 + r * r - p.l4**2) / (2.0 * p.l1 * r))
    theta1 = alpha - beta
    ex, ey = p.l1 * math.cos(theta1), p.l1 * math.sin(theta1)
    phi = math.atan2(y - ey, x - ex)
    return theta1, phi - math.pi


def arm_inverse_kinematics(
    wrist: npt.ArrayLike, shoulder: npt.ArrayLike, upper: float, fore: float
) -> tuple[float, float]:
    """Shoulder (absolute, from ``x``) and elbow (relative) angles of a right arm, rad.

    The elbow is on the lateral (right, ``+x``) side, flexion positive.
    """
    d = np.asarray(wrist, dtype=np.float64) - np.asarray(shoulder, dtype=np.float64)
    r = float(np.hypot(d[0], d[1]))
    if not abs(upper - fore) < r < upper + fore:
        raise ValueError(f"wrist {r:.3f} m from the shoulder is out of the arm's reach")
    cos_el = (r * r - upper**2 - fore**2) / (2.0 * upper * fore)
    elbow = math.acos(max(-1.0, min(1.0, cos_el)))
    k1 = upper + fore * math.cos(elbow)
    k2 = fore * math.sin(elbow)
    shoulder_angle = math.atan2(float(d[1]), float(d[0])) - math.atan2(k2, k1)
    return shoulder_angle, elbow


def _rod_inertia(mass: float, length: float) -> list[float]:
    i = mass * length * length / 12.0
    return [1e-4 * mass, i, i]  # rod along x: small axial, transverse about y and z


def _capsule(
    body: mujoco.MjsBody, name: str, a: float, b: float, radius: float, rgba: list[float]
) -> None:
    g = body.add_geom()
    g.name = name
    g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    g.fromto = [a, 0.0, 0.0, b, 0.0, 0.0]
    g.size = [radius, 0.0, 0.0]
    g.contype = 0
    g.conaffinity = 0
    g.mass = 0.0
    g.rgba = rgba


def _link(
    parent: mujoco.MjsBody,
    name: str,
    pos: list[float],
    joint: str,
    mass: float,
    com: float,
    length: float,
    *,
    damping: float = 0.0,
    frictionloss: float = 0.0,
    armature: float = 0.0,
) -> mujoco.MjsBody:
    body = parent.add_body()
    body.name = name
    body.pos = pos
    body.explicitinertial = True
    body.mass = mass
    body.ipos = [com, 0.0, 0.0]
    body.inertia = _rod_inertia(mass, length)
    j = body.add_joint()
    j.name = joint
    j.type = mujoco.mjtJoint.mjJNT_HINGE
    j.axis = [0.0, 0.0, 1.0]
    j.damping = [damping, 0.0, 0.0]
    j.frictionloss = frictionloss
    j.armature = armature
    return body


def _site(body: mujoco.MjsBody, name: str, pos: list[float]) -> None:
    s = body.add_site()
    s.name = name
    s.pos = pos


def _connect(spec: mujoco.MjSpec, name: str, site1: str, site2: str) -> None:
    eq = spec.add_equality()
    eq.name = name
    eq.type = mujoco.mjtEq.mjEQ_CONNECT
    eq.objtype = mujoco.mjtObj.mjOBJ_SITE
    eq.name1 = site1
    eq.name2 = site2
    eq.solref = list(EQUALITY_SOLREF)


def build_five_bar(
    p: FiveBarParams | None = None,
    arm: ArmAnthropometrics | None = None,
    shoulder: tuple[float, float] = (0.15, -0.95),
    subject: SubjectParams | None = None,
) -> mujoco.MjModel:
    """Compile the robot, optionally holding a subject's arm at the wrist.

    Parameters
    ----------
    p : FiveBarParams, optional
        Robot parameters (defaults satisfy eq. 1).
    arm : ArmAnthropometrics, optional
        The subject's arm; ``None`` builds the robot alone.
    shoulder : (float, float)
        Shoulder (glenohumeral centre) in the robot plane, m.
    subject : SubjectParams, optional
        Passive stiffness and damping of the arm.

    Returns
    -------
    mujoco.MjModel
        Motor joints ``theta1``, ``theta2``; passive joints ``q3``, ``q4``;
        motors ``motor1``, ``motor2`` (gear 50, ctrl in motor-side Nm, so the
        joint torque is at most 96 Nm); sensors ``ft_force``, ``ft_torque`` at
        ``ft_site`` on the clamp; with an arm, joints ``shoulder``, ``elbow``,
        motors ``arm_shoulder``, ``arm_elbow`` and a body ``hand`` at the wrist.
    """
    p = p if p is not None else FiveBarParams()
    if abs(p.decoupling_residual()) > 1e-9:
        raise ValueError(
            f"masses do not satisfy eq. (1) (residual {p.decoupling_residual():.3g}); "
            "use lg4 = m3 lg3 l2 / (m4 l1)"
        )
    subject = subject if subject is not None else SubjectParams()
    spec = mujoco.MjSpec()
    spec.modelname = "five_bar_robot"
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81]  # normal to the plane: no work on the hinges
    world = spec.worldbody
    light = world.add_light()
    light.pos = [0.0, -0.5, 3.0]

    base = world.add_body()
    base.name = "base"
    base.pos = [0.0, 0.0, PLANE_Z]
    g = base.add_geom()
    g.name = "motor_housing"
    g.type = mujoco.mjtGeom.mjGEOM_SPHERE
    g.size = [0.06, 0.0, 0.0]
    g.contype = g.conaffinity = 0
    g.rgba = [0.3, 0.3, 0.35, 1.0]

    steel = [0.55, 0.6, 0.7, 1.0]
    link1 = _link(
        base, "link1", [0.0, 0.0, 0.0], "theta1", p.m1, p.l1 / 2, p.l1,
        damping=p.b_f, frictionloss=p.tau_c, armature=p.armature,
    )  # fmt: skip
    _capsule(link1, "link1_geom", 0.0, p.l1, 0.018, steel)
    own4 = p.m4 - p.clamp_mass
    link4 = _link(link1, "link4", [p.l1, 0.0, 0.0], "q4", own4, p.link4_own_com, p.l2 + p.l4)
    _capsule(link4, "link4_geom", -p.l2, p.l4, 0.016, steel)
    _site(link4, "close4", [-p.l2, 0.0, 0.0])
    clamp = link4.add_body()
    clamp.name = "clamp"
    clamp.pos = [p.l4, 0.0, 0.0]
    clamp.explicitinertial = True
    clamp.mass = p.clamp_mass
    clamp.ipos = [0.0, 0.0, 0.0]
    clamp.inertia = [1e-5, 1e-5, 1e-5]
    cg = clamp.add_geom()
    cg.name = "clamp_geom"
    cg.type = mujoco.mjtGeom.mjGEOM_SPHERE
    cg.size = [0.03, 0.0, 0.0]
    cg.contype = cg.conaffinity = 0
    cg.mass = 0.0
    cg.rgba = [0.9, 0.55, 0.2, 1.0]
    _site(clamp, "ft_site", [0.0, 0.0, 0.0])

    link2 = _link(
        base, "link2", [0.0, 0.0, 0.0], "theta2", p.m2, p.l2 / 2, p.l2,
        damping=p.b_f, frictionloss=p.tau_c, armature=p.armature,
    )  # fmt: skip
    _capsule(link2, "link2_geom", 0.0, p.l2, 0.018, steel)
    link3 = _link(link2, "link3", [p.l2, 0.0, 0.0], "q3", p.m3, p.lg3, p.l1)
    _capsule(link3, "link3_geom", 0.0, p.l1, 0.014, steel)
    _site(link3, "close3", [p.l1, 0.0, 0.0])
    _connect(spec, "closure", "close3", "close4")

    for k, joint in ((1, "theta1"), (2, "theta2")):
        act = spec.add_actuator()
        act.name = f"motor{k}"
        act.target = joint
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [GEAR_RATIO, 0.0, 0.0, 0.0, 0.0, 0.0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-MOTOR_TORQUE_LIMIT_NM, MOTOR_TORQUE_LIMIT_NM]

    s_force = spec.add_sensor()
    s_force.name = "ft_force"
    s_force.type = mujoco.mjtSensor.mjSENS_FORCE
    s_force.objtype = mujoco.mjtObj.mjOBJ_SITE
    s_force.objname = "ft_site"
    s_torque = spec.add_sensor()
    s_torque.name = "ft_torque"
    s_torque.type = mujoco.mjtSensor.mjSENS_TORQUE
    s_torque.objtype = mujoco.mjtObj.mjOBJ_SITE
    s_torque.objname = "ft_site"

    if arm is not None:
        skin = [0.9, 0.75, 0.65, 1.0]
        lu, lf = arm.upper_arm_length_m, arm.forearm_length_m
        torso = world.add_body()
        torso.name = "torso"
        torso.pos = [shoulder[0] - 0.18, shoulder[1] - 0.05, PLANE_Z - 0.25]
        tg = torso.add_geom()
        tg.name = "torso_geom"
        tg.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        tg.fromto = [0.0, 0.0, -0.25, 0.0, 0.0, 0.3]
        tg.size = [0.14, 0.0, 0.0]
        tg.contype = tg.conaffinity = 0
        tg.rgba = [0.5, 0.55, 0.65, 1.0]
        upper = _link(
            world, "upper_arm", [shoulder[0], shoulder[1], PLANE_Z], "shoulder",
            arm.upper_arm_mass_kg, arm.upper_arm_com_m, lu, damping=subject.damping,
        )  # fmt: skip
        _capsule(upper, "upper_arm_geom", 0.0, lu, 0.045, skin)
        fore = _link(
            upper, "forearm", [lu, 0.0, 0.0], "elbow",
            arm.forearm_mass_kg + arm.hand_mass_kg, arm.forearm_com_m, lf,
            damping=subject.damping,
        )  # fmt: skip
        _capsule(fore, "forearm_geom", 0.0, lf, 0.035, skin)
        _site(fore, "wrist", [lf, 0.0, 0.0])
        hand = fore.add_body()
        hand.name = "hand"
        hand.pos = [lf, 0.0, 0.0]
        hg = hand.add_geom()
        hg.name = "hand_geom"
        hg.type = mujoco.mjtGeom.mjGEOM_SPHERE
        hg.pos = [0.5 * arm.hand_length_m, 0.0, 0.0]
        hg.size = [0.25 * arm.hand_length_m, 0.0, 0.0]
        hg.contype = hg.conaffinity = 0
        hg.mass = 0.0
        hg.rgba = skin
        for jname, body in (("shoulder", upper), ("elbow", fore)):
            j = body.joints[0]
            j.stiffness = [subject.stiffness, 0.0, 0.0]
            j.springref = subject.rest_angles[0 if jname == "shoulder" else 1]
            act = spec.add_actuator()
            act.name = f"arm_{jname}"
            act.target = jname
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-80.0, 80.0]
        _connect(spec, "wrist_clamp", "wrist", "ft_site")
    return spec.compile()


def set_pose(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    point: npt.ArrayLike,
    p: FiveBarParams,
    shoulder: tuple[float, float] = (0.15, -0.95),
    arm: ArmAnthropometrics | None = None,
) -> None:
    """Put the robot (and the arm, if any) in the closed pose with the end point at ``point``."""
    th1, th2 = inverse_kinematics(point, p)
    mujoco.mj_resetData(model, data)
    data.qpos[model.joint("theta1").qposadr[0]] = th1
    data.qpos[model.joint("theta2").qposadr[0]] = th2
    data.qpos[model.joint("q3").qposadr[0]] = th1 - th2
    data.qpos[model.joint("q4").qposadr[0]] = th2 + math.pi - th1
    if arm is not None:
        sh, el = arm_inverse_kinematics(
            point, shoulder, arm.upper_arm_length_m, arm.forearm_length_m
        )
        data.qpos[model.joint("shoulder").qposadr[0]] = sh
        data.qpos[model.joint("elbow").qposadr[0]] = el
    mujoco.mj_forward(model, data)


def joint_inertia(theta1: float, theta2: float, p: FiveBarParams | None = None) -> FloatArray:
    """The robot's 2 x 2 inertia matrix in ``(theta1, theta2)`` from MuJoCo (eq. 2).

    Computed on the robot alone by projecting the tree's mass matrix through the
    closure: ``H = T^T M T`` with ``T = d(theta1, q4, theta2, q3) / d(theta1, theta2)``.
    """
    p = p if p is not None else FiveBarParams()
    model = build_five_bar(p)
    data = mujoco.MjData(model)
    set_pose(model, data, forward_kinematics(theta1, theta2, p), p)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    t = np.zeros((model.nv, 2))
    t[model.joint("theta1").dofadr[0], 0] = 1.0
    t[model.joint("theta2").dofadr[0], 1] = 1.0
    t[model.joint("q4").dofadr[0]] = [-1.0, 1.0]
    t[model.joint("q3").dofadr[0]] = [1.0, -1.0]
    return np.asarray(t.T @ full @ t, dtype=np.float64)
