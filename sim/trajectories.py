"""Reference trajectories for the 3-D reaching task (paper 003, Fig. 17).

Each reference starts from a pose close to the body and reaches
``reach_fraction`` of the distance to one of three end points of the patient's
identified workspace (:mod:`sim.workspace`): the maximal reach in front, out to
the affected side, or the point between them; with fractions 0.6, 0.8 and 1.0
these are paper 003's nine references. The end joint angles come from inverse
kinematics of the end point; each joint then follows a third-order ramp scaled
and offset so that it joins the start and end angles smoothly, with still
padding before and after (paper 003: 10 s ramp, 5 s padding).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import mujoco
import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from sim.paths import PlanarPath as PlanarPath  # planar paths of paper 001
from sim.paths import planar_path as planar_path
from sim.patient import JOINT_NAMES
from sim.plants.arm5 import JOINT_RANGES, joint_qpos_indices

if TYPE_CHECKING:
    from sim.workspace import Workspace

__all__ = [
    "REACH_FRACTIONS",
    "ReachReference",
    "cubic_ramp",
    "hand_position",
    "inverse_kinematics",
    "reach_reference",
]

FloatArray = npt.NDArray[np.float64]

CONTROL_PERIOD_S = 0.025
#: The reach fractions of paper 003's references (60, 80, 100 % of the distance).
REACH_FRACTIONS: tuple[float, ...] = (0.6, 0.8, 1.0)


def cubic_ramp(s: npt.ArrayLike) -> FloatArray:
    """Third-order ramp :math:`3s^2 - 2s^3` on ``s`` clipped to [0, 1]."""
    x = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return np.asarray(x * x * (3.0 - 2.0 * x), dtype=np.float64)


def hand_position(
    model: mujoco.MjModel, q: npt.ArrayLike, data: mujoco.MjData | None = None
) -> FloatArray:
    """Hand centre (body ``hand``) in the world frame for joint angles ``q`` (a..e)."""
    d = data if data is not None else mujoco.MjData(model)
    d.qpos[joint_qpos_indices(model)] = np.asarray(q, dtype=np.float64)
    mujoco.mj_kinematics(model, d)
    return np.array(d.body("hand").xpos, dtype=np.float64)


def inverse_kinematics(
    model: mujoco.MjModel,
    target: npt.ArrayLike,
    q_rest: npt.ArrayLike,
    *,
    posture_weight: float = 0.002,
    fixed: tuple[str, ...] = ("d",),
) -> FloatArray:
    """Joint angles (a..e) placing the hand centre at ``target``.

    Solves the redundant problem as bounded nonlinear least squares
    ``min |p(q) - target|^2 + w^2 |q - q_rest|^2`` over the joints that move the
    hand (pronation ``d`` does not and stays at ``q_rest``), within the joint
    ranges.
    """
    goal = np.asarray(target, dtype=np.float64)
    rest = np.asarray(q_rest, dtype=np.float64)
    free = [i for i, j in enumerate(JOINT_NAMES) if j not in fixed]
    lo = np.array([JOINT_RANGES[JOINT_NAMES[i]][0] for i in free])
    hi = np.array([JOINT_RANGES[JOINT_NAMES[i]][1] for i in free])
    data = mujoco.MjData(model)

    def residual(x: FloatArray) -> FloatArray:
        q = rest.copy()
        q[free] = x
        pos = hand_position(model, q, data)
        return np.concatenate([pos - goal, posture_weight * (x - rest[free])])

    x0 = np.clip(rest[free], lo + 1e-6, hi - 1e-6)
    sol = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12)
    q = rest.copy()
    q[free] = sol.x
    return q


@dataclass(frozen=True)
class ReachReference:
    """A sampled joint and hand reference.

    Attributes
    ----------
    t : (N,) sample times from trial start, s
    q, qd : (N, 5) joint reference and its rate, order a..e, rad and rad/s
    hand : (N, 3) hand position the joint reference implies (world frame), m
    phase : (N,) 0 wait, 1 move, 2 hold
    """

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    hand: FloatArray
    phase: npt.NDArray[np.int8]
    start_q: FloatArray
    end_q: FloatArray
    end_point: FloatArray
    duration_s: float


def reach_reference(
    model: mujoco.MjModel,
    *,
    task: Literal["front", "side", "between"] = "front",
    reach_fraction: float = 0.8,
    movement_s: float = 10.0,
    padding_s: float = 5.0,
    control_period_s: float = CONTROL_PERIOD_S,
    workspace: Workspace | None = None,
) -> ReachReference:
    """Build the 3-D reaching reference of paper 003 (Fig. 17).

    Parameters
    ----------
    model : mujoco.MjModel
        The arm from :func:`sim.plants.arm5.build_arm5` (its kinematics).
    task : {"front", "side", "between"}
        Which end point of the workspace the movement heads for.
    reach_fraction : float
        Fraction of the start-to-maximal-reach distance (paper: 0.6, 0.8, 1.0).
    movement_s, padding_s : float
        Ramp duration and still time before and after it, s.
    control_period_s : float
        Sample period, s (40 Hz).
    workspace : Workspace, optional
        The patient's identified workspace; by default the one of an unimpaired
        capacity (:func:`sim.workspace.identify_workspace`).
    """
    from sim.workspace import TARGETS, identify_workspace

    if task not in TARGETS:
        raise ValueError(f"task must be one of {TARGETS}, got {task!r}")
    if not 0.0 < reach_fraction <= 1.0:
        raise ValueError(f"reach_fraction must lie in (0, 1], got {reach_fraction!r}")
    if not movement_s > 0:
        raise ValueError(f"movement_s must be > 0, got {movement_s!r}")
    if not padding_s >= 0:
        raise ValueError(f"padding_s must be >= 0, got {padding_s!r}")
    if not control_period_s > 0:
        raise ValueError(f"control_period_s must be > 0, got {control_period_s!r}")
    ws = workspace if workspace is not None else identify_workspace(model)
    data = mujoco.MjData(model)
    start_q = ws.start_q.copy()
    end_point = ws.end_point(task, reach_fraction)
    end_q = inverse_kinematics(model, end_point, ws.rest_pose(task, reach_fraction))

    duration = movement_s + 2.0 * padding_s
    n = round(duration / control_period_s) + 1
    t = np.arange(n, dtype=np.float64) * control_period_s
    s = (t - padding_s) / movement_s
    ramp = cubic_ramp(s)
    ramp_rate = np.where((s > 0) & (s < 1), 6.0 * s * (1.0 - s) / movement_s, 0.0)
    q = start_q + ramp[:, None] * (end_q - start_q)
    qd = ramp_rate[:, None] * (end_q - start_q)
    hand = np.array([hand_position(model, qi, data) for qi in q])
    phase = np.where(t < padding_s, 0, np.where(t <= padding_s + movement_s, 1, 2)).astype(np.int8)
    return ReachReference(
        t=t,
        q=q,
        qd=qd,
        hand=hand,
        phase=phase,
        start_q=start_q,
        end_q=end_q,
        end_point=end_point,
        duration_s=duration,
    )
