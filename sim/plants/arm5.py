"""A 5-DOF human arm in a spring-unweighing exoskeleton (paper 003, eq. (11)).

Built with :class:`mujoco.MjSpec` from the patient's anthropometrics. World frame:
x forward, y to the patient's left, z up; a right (affected) arm with the
glenohumeral centre at :data:`SHOULDER_POS`.

Anthropomorphic coordinates q_u = [a, b, c, d, e] (paper 003, Fig. 15(c)):

``a``  plane of elevation / horizontal abduction: rotation about the vertical
       through the shoulder; 0 = elevation plane straight ahead, positive
       towards the affected (right, -y) side.
``b``  elevation in that plane, about the anterior deltoid axis (shoulder
       flexion); 0 = arm hanging, positive raises the arm. Stimulated: anterior
       deltoid. The axis is fixed to the shoulder and person-dependent (paper
       003: "two person-dependent parameters"): ``deltoid_axis_tilt`` rotates the
       nominal axis (-y in the elevation plane) by a yaw about z and a pitch about
       x; :func:`sim.workspace.fit_deltoid_axis` recovers it from elbow positions.
``c``  humeral axial rotation about the upper arm's long axis; positive =
       internal rotation of the right arm.
``d``  forearm pronation/supination about the forearm's long axis; positive =
       pronation (palm turning down when reaching).
``e``  elbow flexion; 0 = straight arm, positive flexes. Stimulated: triceps
       (extension, negative torque).

a, b, c form an intrinsic z-y'-z'' sequence (like ISB's plane of elevation,
elevation, axial rotation) in the body ``upper_arm``; e is in ``forearm``, d in
``hand``. MuJoCo orders qpos by the tree, so ``qpos = [a, b, c, e, d]``: use
:func:`joint_qpos_indices` rather than assuming the order.

Ranges (rad): a -0.6..1.6, b -0.2..2.4, c -1.2..1.2, d -1.5..1.5, e 0..2.27
(:data:`JOINT_RANGES`).

The exoskeleton's springs are modelled as a gravity-compensating generalized
force of ``support_fraction`` times the arm's gravity torque, i.e.
``K_u(q) = -f G_u(q)`` in eq. (11), with ``f`` the configured fraction capped so
that the springs never carry more than the Armeo Spring's 6.3 kg
(:func:`spring_support_fraction`). It is implemented with MuJoCo's body
``gravcomp`` (an upward force ``f m_i g`` at every segment's COM, which maps
through the COM Jacobians to exactly that fraction of the gravity torque on every
joint, computed in C every step); :func:`spring_support_torque` is the same
formula written out, ``K_u = -f sum_i m_i J_{c,i}^T g``.

Passive joint properties (the ``F_u`` of eq. (11) without stimulation): viscous
damping 0.5 Nm s/rad (MyoSuite), a weak linear tone towards a rest pose
(:data:`PASSIVE_STIFFNESS`, :data:`PASSIVE_REST`, MuJoCo joint springs) and soft
end stops at the joint ranges. Spasticity, a velocity-dependent stretch reflex,
is applied by the station each control period.

The segments' inertial parameters default to Winter / de Leva's tables for the
patient's anthropometrics; :class:`ArmDynamics` sets them explicitly (mass, COM
distance along the segment, transverse and axial inertia about the COM). The
plant of a population patient departs from the tables
(:meth:`ArmDynamics.perturbed`); the controllers' model keeps the tables' form
(COM and gyration as fixed fractions of the measured lengths, inertia
proportional to mass) with the segment masses identified from the session's own
static holds and excitation (:func:`sim.identify.fit_arm`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import mujoco
import numpy as np
import numpy.typing as npt

from sim.patient import (
    FOREARM_GYRATION_FRACTION,
    HAND_GYRATION_FRACTION,
    JOINT_NAMES,
    UPPER_ARM_GYRATION_FRACTION,
    ArmAnthropometrics,
)

__all__ = [
    "ARMEO_MAX_SUPPORT_KG",
    "FES_ACTUATORS",
    "HOME_POSE",
    "JOINT_RANGES",
    "PASSIVE_REST",
    "PASSIVE_STIFFNESS",
    "SEGMENTS",
    "SHOULDER_POS",
    "VOLUNTARY_ACTUATORS",
    "ArmDynamics",
    "SegmentInertia",
    "build_arm5",
    "deltoid_axis",
    "joint_dof_indices",
    "joint_qpos_indices",
    "set_voluntary_impedance",
    "spring_support_fraction",
    "spring_support_torque",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

SHOULDER_POS = (0.0, -0.18, 1.25)
TIMESTEP_S = 0.0025  # 10 physics steps per 40 Hz control period
JOINT_DAMPING = 0.5  # Nm s/rad (MyoSuite myoElbow)
#: Reflected inertia of the exoskeleton segments at each joint, kg m^2 (default).
EXO_ARMATURE = 0.02
#: Largest weight the Armeo Spring's springs carry, kg (docs/MODELS.md#3-d-arm; the support
#: falls linearly with the upper-module angle at 0.046-0.082 kg/deg, which the
#: fraction-of-gravity model folds into one configurable fraction).
ARMEO_MAX_SUPPORT_KG = 6.3
#: Passive joint stiffness, Nm/rad, and the rest pose it pulls towards (defaults).
PASSIVE_STIFFNESS: dict[str, float] = {"a": 0.2, "b": 0.3, "c": 0.2, "d": 0.05, "e": 0.5}
PASSIVE_REST: dict[str, float] = {"a": 0.0, "b": 0.3, "c": 0.0, "d": 0.0, "e": 2.0}

#: Joint ranges, rad, order a..e.
JOINT_RANGES: dict[str, tuple[float, float]] = {
    "a": (-0.6, 1.6),
    "b": (-0.2, 2.4),
    "c": (-1.2, 1.2),
    "d": (-1.5, 1.5),
    "e": (0.0, 2.27),  # 0-130 deg
}
#: Start of every trial: upper arm slightly raised, elbow at ~90 deg, hand near the body.
HOME_POSE: dict[str, float] = {"a": 0.0, "b": 0.35, "c": 0.0, "d": 0.0, "e": 1.6}

#: Stimulation actuators: name -> (joint, gear). ctrl is the muscle torque, Nm >= 0.
FES_ACTUATORS: dict[str, tuple[str, float]] = {
    "fes_deltoid": ("b", 1.0),  # anterior deltoid: shoulder flexion
    "fes_triceps": ("e", -1.0),  # triceps: elbow extension
}
FES_TORQUE_LIMIT_NM = 20.0
VOLUNTARY_DRIVE_LIMIT_NM = 500.0
#: Voluntary actuators: name -> (joint, max |torque| Nm). Each is a general
#: actuator with force ``ctrl - K q - D q'``: ``ctrl`` (the "drive", Nm) is the
#: patient's descending command, updated at the control rate, and the affine
#: bias is the patient's segmental (muscle + reflex) stiffness ``K`` and damping
#: ``D``, evaluated every physics step. ``set_voluntary_impedance`` sets them.
#: With K = D = 0 the actuator is a plain torque motor.
VOLUNTARY_ACTUATORS: dict[str, tuple[str, float]] = {
    "vol_a": ("a", 25.0),
    "vol_b": ("b", 25.0),
    "vol_c": ("c", 15.0),
    "vol_d": ("d", 4.0),
    "vol_e": ("e", 15.0),
}

_JOINT_AXES: dict[str, tuple[float, float, float]] = {
    "a": (0.0, 0.0, -1.0),
    "b": (0.0, -1.0, 0.0),
    "c": (0.0, 0.0, 1.0),
    "d": (0.0, 0.0, 1.0),
    "e": (0.0, -1.0, 0.0),
}


def _segment_inertia(mass: float, length: float, gyration: float) -> list[float]:
    transverse = mass * (gyration * length) ** 2
    axial = 0.1 * transverse
    return [transverse, transverse, axial]


#: The three rigid segments, in tree order.
SEGMENTS: tuple[str, ...] = ("upper_arm", "forearm", "hand")


@dataclass(frozen=True)
class SegmentInertia:
    """Inertial parameters of one segment: mass, COM distance and inertia about the COM.

    ``com_m`` is the distance of the COM from the segment's proximal joint along
    its long axis (the hand's from its own origin, the hand centre); the
    inertias are the transverse and axial moments about the COM, kg m^2.
    """

    mass_kg: float
    com_m: float
    transverse_kgm2: float
    axial_kgm2: float

    def __post_init__(self) -> None:
        if not (self.mass_kg > 0 and self.transverse_kgm2 > 0 and self.axial_kgm2 > 0):
            raise ValueError("segment mass and inertias must be > 0")

    def with_mass(self, mass_kg: float) -> SegmentInertia:
        """The same segment with another mass: COM kept, inertia proportional to mass."""
        k = float(mass_kg) / self.mass_kg
        return replace(
            self,
            mass_kg=float(mass_kg),
            transverse_kgm2=k * self.transverse_kgm2,
            axial_kgm2=k * self.axial_kgm2,
        )


@dataclass(frozen=True)
class ArmDynamics:
    """The inertial parameters of the arm's three segments (upper arm, forearm, hand)."""

    upper_arm: SegmentInertia
    forearm: SegmentInertia
    hand: SegmentInertia

    @classmethod
    def from_anthropometrics(cls, arm: ArmAnthropometrics) -> ArmDynamics:
        """Winter / de Leva's tables: masses from body mass, COM and gyration from lengths."""

        def seg(mass: float, com: float, length: float, gyration: float) -> SegmentInertia:
            tr, _, ax = _segment_inertia(mass, length, gyration)
            return SegmentInertia(mass, com, tr, ax)

        return cls(
            seg(
                arm.upper_arm_mass_kg,
                arm.upper_arm_com_m,
                arm.upper_arm_length_m,
                UPPER_ARM_GYRATION_FRACTION,
            ),
            seg(
                arm.forearm_mass_kg,
                arm.forearm_com_m,
                arm.forearm_length_m,
                FOREARM_GYRATION_FRACTION,
            ),
            seg(arm.hand_mass_kg, 0.0, arm.hand_length_m, HAND_GYRATION_FRACTION),
        )

    @classmethod
    def unit_form(cls, arm: ArmAnthropometrics) -> ArmDynamics:
        """The tables' form from the segment lengths alone, at 1 kg per segment.

        COM distances and gyration radii are the tables' fractions of the measured
        lengths; :meth:`with_masses` gives the arm of any segment masses in this form
        (the controllers' arm model: it does not depend on the body mass).
        """

        def seg(com: float, length: float, gyration: float) -> SegmentInertia:
            tr, _, ax = _segment_inertia(1.0, length, gyration)
            return SegmentInertia(1.0, com, tr, ax)

        return cls(
            seg(arm.upper_arm_com_m, arm.upper_arm_length_m, UPPER_ARM_GYRATION_FRACTION),
            seg(arm.forearm_com_m, arm.forearm_length_m, FOREARM_GYRATION_FRACTION),
            seg(0.0, arm.hand_length_m, HAND_GYRATION_FRACTION),
        )

    def segments(self) -> tuple[SegmentInertia, SegmentInertia, SegmentInertia]:
        return (self.upper_arm, self.forearm, self.hand)

    @property
    def masses(self) -> tuple[float, float, float]:
        return (self.upper_arm.mass_kg, self.forearm.mass_kg, self.hand.mass_kg)

    def with_masses(self, masses: Sequence[float]) -> ArmDynamics:
        """The same form (COMs, inertia per kg) with other segment masses, kg."""
        if len(masses) != 3 or not all(float(m) > 0 for m in masses):
            raise ValueError(f"need three segment masses > 0, got {masses!r}")
        u, f, h = (s.with_mass(float(m)) for s, m in zip(self.segments(), masses, strict=True))
        return ArmDynamics(u, f, h)

    def perturbed(
        self, rng: np.random.Generator, mass_sd: float, com_sd: float, inertia_sd: float
    ) -> ArmDynamics:
        """A patient's departure from the tables: each segment's mass, COM and inertia scaled.

        Relative normal spreads (clipped at 2.5 sd); the hand's COM stays at its centre.
        """

        def f(sd: float) -> float:
            return float(np.clip(1.0 + sd * rng.standard_normal(), 1.0 - 2.5 * sd, 1.0 + 2.5 * sd))

        out = []
        for seg in self.segments():
            k_m, k_c, k_i = f(mass_sd), f(com_sd), f(inertia_sd)
            out.append(
                SegmentInertia(
                    seg.mass_kg * k_m,
                    seg.com_m * k_c,
                    seg.transverse_kgm2 * k_m * k_i,
                    seg.axial_kgm2 * k_m * k_i,
                )
            )
        return ArmDynamics(*out)

    def first_moments(self, arm: ArmAnthropometrics) -> tuple[float, float]:
        """Gravity's two parameters, kg m: the arm's first moment about the shoulder along
        the upper arm, ``m_u c_u + (m_f + m_h) l_u``, and the forearm and hand's about the
        elbow along the forearm, ``m_f c_f + m_h (l_f + d_h)`` (the gravity torque on
        every joint is linear in these two)."""
        u, f, h = self.segments()
        lu = arm.upper_arm_length_m
        to_hand = arm.forearm_length_m + arm.hand_centre_m
        return (
            u.mass_kg * u.com_m + (f.mass_kg + h.mass_kg) * lu,
            f.mass_kg * f.com_m + h.mass_kg * (to_hand + h.com_m),
        )


def deltoid_axis(tilt: tuple[float, float] = (0.0, 0.0)) -> FloatArray:
    """Axis of joint b in the elevation-plane frame for a (yaw, pitch) tilt, unit vector.

    The nominal axis is -y (elevation forward); ``tilt = (yaw, pitch)`` rotates it
    by ``yaw`` about z and then ``pitch`` about x (rad).
    """
    yaw, pitch = (float(x) for x in tilt)
    if not (abs(yaw) < 0.8 and abs(pitch) < 0.8):
        raise ValueError(f"deltoid axis tilt must be within +-0.8 rad, got {tilt!r}")
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0, 0, 1]])
    rx = np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(pitch), -np.sin(pitch)], [0.0, np.sin(pitch), np.cos(pitch)]]
    )
    return np.asarray(rx @ rz @ np.array([0.0, -1.0, 0.0]), dtype=np.float64)


def spring_support_fraction(arm: ArmAnthropometrics, requested: float) -> float:
    """The fraction of the arm's weight the springs carry: ``requested``, capped at 6.3 kg."""
    if not 0.0 <= requested <= 1.0:
        raise ValueError(f"support_fraction must lie in [0, 1], got {requested!r}")
    arm_mass = arm.upper_arm_mass_kg + arm.forearm_mass_kg + arm.hand_mass_kg
    return float(min(requested, ARMEO_MAX_SUPPORT_KG / arm_mass))


def spring_support_torque(
    model: mujoco.MjModel, data: mujoco.MjData, fraction: float
) -> FloatArray:
    """Unweighing torque at joints a..e, Nm: ``-K_u = f sum_i m_i J_{c,i}^T (-g)`` (eq. 11).

    Needs the kinematics of ``data`` to be current (``mj_kinematics``/``mj_forward``).
    """
    jac = np.zeros((3, model.nv))
    out = np.zeros(model.nv)
    up = -np.asarray(model.opt.gravity, dtype=np.float64)
    for name in ("upper_arm", "forearm", "hand"):
        bid = model.body(name).id
        mujoco.mj_jacBodyCom(model, data, jac, None, bid)
        out += fraction * model.body_mass[bid] * (jac.T @ up)
    return np.asarray(out[joint_dof_indices(model)], dtype=np.float64)


def _set_inertial(body: mujoco.MjsBody, seg: SegmentInertia) -> None:
    body.mass = seg.mass_kg
    body.ipos = [0.0, 0.0, -seg.com_m]
    body.inertia = [seg.transverse_kgm2, seg.transverse_kgm2, seg.axial_kgm2]


def _add_joint(
    body: mujoco.MjsBody, name: str, axis: tuple[float, float, float] | FloatArray | None = None
) -> None:
    joint = body.add_joint()
    joint.name = name
    joint.type = mujoco.mjtJoint.mjJNT_HINGE
    joint.axis = list(_JOINT_AXES[name] if axis is None else axis)
    joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    joint.range = JOINT_RANGES[name]
    joint.damping = [JOINT_DAMPING, 0.0, 0.0]
    joint.stiffness = [PASSIVE_STIFFNESS[name], 0.0, 0.0]
    joint.springref = PASSIVE_REST[name]
    joint.armature = EXO_ARMATURE


def _add_exo_rod(
    body: mujoco.MjsBody, name: str, start: list[float], end: list[float], radius: float = 0.012
) -> None:
    """A visual-only exoskeleton segment (geom group 1, no contact, no mass)."""
    geom = body.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    geom.fromto = [*start, *end]
    geom.size = [radius, 0.0, 0.0]
    geom.contype = 0
    geom.conaffinity = 0
    geom.group = 1
    geom.rgba = [0.55, 0.58, 0.62, 1.0]


def _add_capsule(body: mujoco.MjsBody, name: str, length: float, radius: float) -> None:
    geom = body.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    geom.fromto = [0.0, 0.0, 0.0, 0.0, 0.0, -length]
    geom.size = [radius, 0.0, 0.0]
    geom.contype = 0
    geom.conaffinity = 0
    geom.rgba = [0.85, 0.7, 0.6, 1.0]


def build_arm5(
    arm: ArmAnthropometrics,
    support_fraction: float = 0.5,
    *,
    deltoid_axis_tilt: tuple[float, float] = (0.0, 0.0),
    timestep: float = TIMESTEP_S,
    dynamics: ArmDynamics | None = None,
) -> mujoco.MjModel:
    """Compile the 5-DOF arm of paper 003 eq. (11) for one patient.

    Parameters
    ----------
    arm : ArmAnthropometrics
        Segment lengths and body mass; segment masses, COMs and inertias follow
        Winter / de Leva (see :mod:`sim.patient`).
    support_fraction : float
        Fraction (0-1) of the arm's gravity torque carried by the exoskeleton's
        springs (the unweighing term ``K_u`` of eq. (11)), capped at the Armeo
        Spring's 6.3 kg (:func:`spring_support_fraction`).
    deltoid_axis_tilt : (float, float)
        Yaw and pitch (rad) of the anterior deltoid axis, see :func:`deltoid_axis`.
    timestep : float
        Physics time step, s (the plant uses 2.5 ms; a coarser copy serves as the
        controller's model).
    dynamics : ArmDynamics, optional
        The segments' masses, COMs and inertias; default Winter / de Leva's tables
        (:meth:`ArmDynamics.from_anthropometrics`).

    Returns
    -------
    mujoco.MjModel
        Bodies ``thorax`` (static), ``upper_arm``, ``forearm``, ``hand`` (its
        origin is the hand centre, the tracked point); joints ``a``-``e`` with
        ranges, damping and armature; motors ``fes_deltoid`` (b), ``fes_triceps``
        (e, extension), ``vol_a``-``vol_e`` (voluntary torque); keyframe ``home``.
    """
    support_fraction = spring_support_fraction(arm, support_fraction)
    if not 0.0 < timestep <= 0.025:
        raise ValueError(f"timestep must lie in (0, 0.025], got {timestep!r}")
    spec = mujoco.MjSpec()
    spec.modelname = "arm5_exo"
    spec.compiler.degree = False  # every angle here is in radians
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81]

    world = spec.worldbody
    light = world.add_light()
    light.pos = [0.0, 0.0, 3.0]

    thorax = world.add_body()
    thorax.name = "thorax"
    thorax.pos = [0.0, 0.0, 1.05]
    trunk = thorax.add_geom()
    trunk.name = "trunk"
    trunk.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    trunk.fromto = [0.0, 0.0, -0.3, 0.0, 0.0, 0.15]
    trunk.size = [0.12, 0.0, 0.0]
    trunk.contype = 0
    trunk.conaffinity = 0
    trunk.rgba = [0.5, 0.55, 0.65, 1.0]

    lu, lf = arm.upper_arm_length_m, arm.forearm_length_m
    dyn = dynamics if dynamics is not None else ArmDynamics.from_anthropometrics(arm)
    # exoskeleton: a post behind the shoulder and an arm over it (visual only)
    sx, sy, sz = SHOULDER_POS
    _add_exo_rod(thorax, "exo_post", [sx - 0.2, sy - 0.15, -0.35], [sx - 0.2, sy - 0.15, sz - 0.9])
    _add_exo_rod(
        thorax, "exo_boom", [sx - 0.2, sy - 0.15, sz - 0.9], [sx, sy - 0.08, sz - 1.05 + 0.1]
    )
    upper = world.add_body()
    upper.name = "upper_arm"
    upper.pos = list(SHOULDER_POS)
    upper.explicitinertial = True
    _set_inertial(upper, dyn.upper_arm)
    upper.gravcomp = support_fraction
    _add_joint(upper, "a")
    _add_joint(upper, "b", deltoid_axis(deltoid_axis_tilt))
    _add_joint(upper, "c")
    _add_capsule(upper, "upper_arm_geom", lu, 0.045)
    _add_exo_rod(upper, "exo_upper", [0.0, -0.075, 0.0], [0.0, -0.075, -0.9 * lu])

    fore = upper.add_body()
    fore.name = "forearm"
    fore.pos = [0.0, 0.0, -lu]
    fore.explicitinertial = True
    _set_inertial(fore, dyn.forearm)
    fore.gravcomp = support_fraction
    _add_joint(fore, "e")
    _add_capsule(fore, "forearm_geom", lf, 0.035)
    _add_exo_rod(fore, "exo_forearm", [0.0, -0.065, -0.05], [0.0, -0.065, -0.95 * lf])
    _add_exo_rod(fore, "exo_cuff", [0.0, -0.065, -0.6 * lf], [0.0, 0.04, -0.6 * lf], 0.01)

    hand = fore.add_body()
    hand.name = "hand"
    hand.pos = [0.0, 0.0, -(lf + arm.hand_centre_m)]
    hand.explicitinertial = True
    _set_inertial(hand, dyn.hand)
    hand.gravcomp = support_fraction
    _add_joint(hand, "d")
    sphere = hand.add_geom()
    sphere.name = "hand_geom"
    sphere.type = mujoco.mjtGeom.mjGEOM_SPHERE
    sphere.size = [0.25 * arm.hand_length_m, 0.0, 0.0]
    sphere.contype = 0
    sphere.conaffinity = 0
    sphere.rgba = [0.9, 0.75, 0.65, 1.0]
    site = hand.add_site()
    site.name = "hand_centre"

    for name, (joint, gear) in FES_ACTUATORS.items():
        act = spec.add_actuator()
        act.name = name
        act.target = joint
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [gear, 0.0, 0.0, 0.0, 0.0, 0.0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [0.0, FES_TORQUE_LIMIT_NM]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [0.0, FES_TORQUE_LIMIT_NM]
    for name, (joint, limit) in VOLUNTARY_ACTUATORS.items():
        # force = ctrl - K q - D q' (affine bias); K, D are the patient's
        # stiffness and damping, set per trial (zero here), so ctrl is the
        # voluntary torque itself until a patient model sets them.
        act = spec.add_actuator()
        act.name = name
        act.target = joint
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = 1.0
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-VOLUNTARY_DRIVE_LIMIT_NM, VOLUNTARY_DRIVE_LIMIT_NM]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]

    # qpos follows the tree: [a, b, c, e, d].
    tree_order = ("a", "b", "c", "e", "d")
    key = spec.add_key()
    key.name = "home"
    key.qpos = [HOME_POSE[j] for j in tree_order]

    model = spec.compile()
    return model


def joint_qpos_indices(model: mujoco.MjModel) -> IntArray:
    """qpos addresses of joints a..e, in that order."""
    return np.array([model.jnt_qposadr[model.joint(j).id] for j in JOINT_NAMES], dtype=np.intp)


def joint_dof_indices(model: mujoco.MjModel) -> IntArray:
    """qvel / qfrc addresses of joints a..e, in that order."""
    return np.array([model.jnt_dofadr[model.joint(j).id] for j in JOINT_NAMES], dtype=np.intp)


def set_voluntary_impedance(
    model: mujoco.MjModel, stiffness: npt.ArrayLike, damping: npt.ArrayLike
) -> None:
    """Set the stiffness (Nm/rad) and damping (Nm s/rad) of ``vol_a``..``vol_e``."""
    k = np.asarray(stiffness, dtype=np.float64)
    d = np.asarray(damping, dtype=np.float64)
    if k.shape != (5,) or d.shape != (5,):
        raise ValueError("stiffness and damping must have shape (5,)")
    if not (np.all(k >= 0) and np.all(d >= 0)):
        raise ValueError("stiffness and damping must be >= 0 (and not NaN)")
    for i, name in enumerate(VOLUNTARY_ACTUATORS):
        aid = model.actuator(name).id
        model.actuator_biasprm[aid, 1] = -k[i]
        model.actuator_biasprm[aid, 2] = -d[i]
