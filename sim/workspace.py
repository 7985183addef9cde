"""The patient's 3-D workspace and the anterior deltoid axis (paper 003, 3-D system).

Paper 003 builds nine reference trajectories per patient from their identified
workspace: the maximal arm extension straight ahead and out to the affected side,
and a third point interpolated between them; each reference reaches 60, 80 or
100 % of the distance from a start point close to the body (see
:func:`sim.trajectories.reach_reference`). In simulation the workspace comes from
the virtual patient's capacity, the active range of each joint in the
exoskeleton (:class:`ReachCapacity`).

The model's anterior deltoid axis is found "by simply applying FES to the
anterior deltoid and recording the resulting movements of the human arm ... by
fitting a plane to the elbow position by least mean squares optimization. The
vector perpendicular to the plane ... then equates to the required anterior
deltoid axis" (:func:`fit_deltoid_axis`).

World frame as in :mod:`sim.plants.arm5`: x forward, y left, z up; right
(affected) arm, so "to the affected side" is -y.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np
import numpy.typing as npt

from sim.patient import JOINT_NAMES
from sim.plants.arm5 import HOME_POSE, JOINT_RANGES, joint_qpos_indices

__all__ = [
    "TARGETS",
    "DeltoidAxisFit",
    "ReachCapacity",
    "Workspace",
    "fit_deltoid_axis",
    "identify_workspace",
    "tilt_from_axis",
]

FloatArray = npt.NDArray[np.float64]
Target = Literal["front", "side", "between"]
#: The three end points of paper 003's nine references.
TARGETS: tuple[Target, ...] = ("front", "side", "between")


@dataclass(frozen=True)
class ReachCapacity:
    """Active range of each joint the patient reaches with the exoskeleton (rad).

    Defaults for an unimpaired arm; :meth:`for_impairment` narrows shoulder
    elevation and elbow extension, the deficits typical after stroke (defaults,
    not published values).

    Parameters
    ----------
    ranges : dict
        Joint name (a..e) -> (low, high), within :data:`sim.plants.arm5.JOINT_RANGES`.
    side_angle_rad : float
        Direction of the "out to the affected side" reach, measured horizontally
        from straight ahead towards the affected side.
    """

    ranges: dict[str, tuple[float, float]] = field(
        default_factory=lambda: {
            "a": (-0.3, 1.3),
            "b": (0.0, 1.5),
            "c": (-0.6, 0.6),
            "d": (-0.5, 0.5),
            "e": (0.1, 2.2),
        }
    )
    side_angle_rad: float = 1.0

    def __post_init__(self) -> None:
        if set(self.ranges) != set(JOINT_NAMES):
            raise ValueError(f"ranges must name every joint {JOINT_NAMES}")
        for j, (lo, hi) in self.ranges.items():
            jlo, jhi = JOINT_RANGES[j]
            if not jlo <= lo < hi <= jhi:
                raise ValueError(f"capacity range of {j} must lie in {JOINT_RANGES[j]}")
        if not 0.0 < self.side_angle_rad < 1.6:
            raise ValueError("side_angle_rad must lie in (0, 1.6)")

    @classmethod
    def for_impairment(cls, impairment: float) -> ReachCapacity:
        """Capacity of a patient with ``impairment`` (0-1) of joints b and e."""
        if not 0.0 <= impairment <= 1.0:
            raise ValueError(f"impairment must lie in [0, 1], got {impairment!r}")
        base = cls()
        ranges = dict(base.ranges)
        ranges["b"] = (0.0, 1.5 - 0.4 * impairment)
        ranges["e"] = (0.1 + 0.4 * impairment, 2.2)
        return cls(ranges=ranges)


@dataclass(frozen=True)
class Workspace:
    """End points (world frame, m) and joint poses (a..e, rad) of one patient's tasks."""

    start_q: FloatArray
    start_point: FloatArray
    poses: dict[str, FloatArray]
    points: dict[str, FloatArray]

    def end_point(self, target: Target, reach_fraction: float) -> FloatArray:
        """The point ``reach_fraction`` of the way from the start point to ``target``."""
        if target not in self.points:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        if not 0.0 < reach_fraction <= 1.0:
            raise ValueError(f"reach_fraction must lie in (0, 1], got {reach_fraction!r}")
        return np.asarray(
            self.start_point + reach_fraction * (self.points[target] - self.start_point)
        )

    def rest_pose(self, target: Target, reach_fraction: float) -> FloatArray:
        """Posture prior for the inverse kinematics of :meth:`end_point`."""
        return np.asarray(self.start_q + reach_fraction * (self.poses[target] - self.start_q))


def _hand(model: mujoco.MjModel, data: mujoco.MjData, q: FloatArray) -> FloatArray:
    data.qpos[joint_qpos_indices(model)] = q
    mujoco.mj_kinematics(model, data)
    return np.array(data.body("hand").xpos, dtype=np.float64)


def _max_reach(capacity: ReachCapacity, angle: float) -> FloatArray:
    """Pose of the maximal horizontal reach in direction ``angle`` (0 = ahead, + affected side).

    Within the capacity the hand goes furthest with the elevation plane turned
    to the direction (a), the arm raised as close to horizontal as it can (b),
    no axial rotation (c) and the elbow as straight as it can (e).
    """
    r = capacity.ranges
    home = np.array([HOME_POSE[j] for j in JOINT_NAMES])
    q = np.array(
        [
            np.clip(angle, *r["a"]),
            np.clip(0.5 * np.pi, *r["b"]),
            np.clip(0.0, *r["c"]),
            np.clip(home[3], *r["d"]),
            r["e"][0],
        ]
    )
    return np.asarray(q, dtype=np.float64)


def identify_workspace(model: mujoco.MjModel, capacity: ReachCapacity | None = None) -> Workspace:
    """The virtual patient's workspace: maximal reach ahead, to the affected side, and between.

    Parameters
    ----------
    model : mujoco.MjModel
        The arm of :func:`sim.plants.arm5.build_arm5` (its kinematics).
    capacity : ReachCapacity, optional
        Active joint ranges; the unimpaired default when omitted.

    Returns
    -------
    Workspace
        Start pose :data:`sim.plants.arm5.HOME_POSE` (hand close to the body) and
        the end points ``front``, ``side`` (maximal horizontal reach along the
        directions), ``between`` (their midpoint, paper 003's interpolated point).
    """
    cap = capacity if capacity is not None else ReachCapacity()
    data = mujoco.MjData(model)
    start_q = np.array([HOME_POSE[j] for j in JOINT_NAMES])
    start_point = _hand(model, data, start_q)
    front = _max_reach(cap, 0.0)
    side = _max_reach(cap, cap.side_angle_rad)
    points = {"front": _hand(model, data, front), "side": _hand(model, data, side)}
    points["between"] = 0.5 * (points["front"] + points["side"])
    poses = {"front": front, "side": side, "between": 0.5 * (front + side)}
    return Workspace(start_q=start_q, start_point=start_point, poses=poses, points=points)


@dataclass(frozen=True)
class DeltoidAxisFit:
    """Result of :func:`fit_deltoid_axis`.

    Attributes
    ----------
    axis : (3,) unit normal of the fitted plane, oriented like the model's b axis
        (raising the arm forwards is positive rotation).
    rms_residual_m : RMS distance of the elbow positions from the plane, m.
    """

    axis: FloatArray
    rms_residual_m: float


def fit_deltoid_axis(
    elbow_positions: npt.ArrayLike, reference_axis: npt.ArrayLike = (0.0, -1.0, 0.0)
) -> DeltoidAxisFit:
    """Fit the anterior deltoid axis from elbow positions under deltoid stimulation.

    The elbow rotates about the axis through the shoulder pivot, so its positions
    lie on a plane perpendicular to the axis. The plane is fitted by total least
    squares (the right singular vector of the centred positions with the smallest
    singular value is its normal), paper 003, section "Experimental Results with
    Unimpaired Subjects".

    Parameters
    ----------
    elbow_positions : (n, 3) array
        Recorded elbow positions, m (at least 3, not collinear).
    reference_axis : (3,) array
        The nominal axis; the fitted normal is given its sign. The axis runs
        through the glenohumeral centre, so only its direction is fitted.
    """
    pts = np.asarray(elbow_positions, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 3:
        raise ValueError("elbow_positions must be an (n >= 3, 3) array")
    if not np.all(np.isfinite(pts)):
        raise ValueError("elbow_positions must be finite")
    centred = pts - pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    if not sv[1] > 1e-6 * max(sv[0], 1e-12):
        raise ValueError("elbow positions are collinear: the plane is undetermined")
    normal = vt[2] / np.linalg.norm(vt[2])
    if normal @ np.asarray(reference_axis, dtype=np.float64) < 0:
        normal = -normal
    residual = float(np.sqrt(np.mean((centred @ normal) ** 2)))
    return DeltoidAxisFit(axis=np.asarray(normal), rms_residual_m=residual)


def tilt_from_axis(axis: npt.ArrayLike) -> tuple[float, float]:
    """(yaw, pitch) of :func:`sim.plants.arm5.deltoid_axis` that give ``axis`` (at a = 0).

    ``deltoid_axis`` is ``R_x(pitch) R_z(yaw) (0, -1, 0) = (sin yaw, -cos yaw cos pitch,
    -cos yaw sin pitch)``.
    """
    n = np.asarray(axis, dtype=np.float64)
    n = n / np.linalg.norm(n)
    yaw = float(np.arcsin(np.clip(n[0], -1.0, 1.0)))
    pitch = float(np.arctan2(-n[2], -n[1]))
    return yaw, pitch
