"""Safety limits and the e-stop latch, enforced in the session process.

Commands are named by unit suffix: ``*_us`` are stimulation pulse widths,
``*_nm`` motor torques. The supervisor is independent of the controller and of
the API's validation: it clips, reports what it did, and zeroes everything while
latched.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "ABSOLUTE_MAX_PULSE_WIDTH_US",
    "MotionLimits",
    "SafetyEvent",
    "SafetyLimits",
    "SafetySupervisor",
    "check_motion",
]


@dataclass(frozen=True)
class SafetyEvent:
    """A safety trip or limit action, reported as a session event (never a crash)."""

    cause: str  # "estop" | "pulse_width_clipped" | "torque_clipped" | "speed" | "workspace" | ...
    detail: str
    t: float


#: No configuration can raise stimulation above this.
ABSOLUTE_MAX_PULSE_WIDTH_US = 300.0


@dataclass(frozen=True)
class SafetyLimits:
    """Limits the supervisor enforces.

    Parameters
    ----------
    max_pulse_width_us : float
        Patient's maximum stimulation pulse width; clamped to 300 us whatever
        is configured.
    max_joint_torque_nm : float
        Largest magnitude of any motor torque command.
    max_joint_speed_rad_s : float
        Joint speed beyond which the supervisor trips a protective stop.
    """

    max_pulse_width_us: float = ABSOLUTE_MAX_PULSE_WIDTH_US
    max_joint_torque_nm: float = 30.0
    max_joint_speed_rad_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("max_pulse_width_us", "max_joint_torque_nm", "max_joint_speed_rad_s"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if math.isnan(self.max_pulse_width_us):
            raise ValueError("max_pulse_width_us must not be NaN")

    @property
    def pulse_width_limit_us(self) -> float:
        """The pulse-width ceiling actually applied, us (never above 300)."""
        return min(self.max_pulse_width_us, ABSOLUTE_MAX_PULSE_WIDTH_US)


class SafetySupervisor:
    """Clips commands to :class:`SafetyLimits` and holds the e-stop latch.

    ``estop()`` may be called from any thread. While latched (by ``estop()`` or a
    protective stop on over-speed), ``filter`` returns every command as zero until
    ``reset()``. Clipping events are reported when a channel starts to be clipped,
    not on every period, so a saturating trial gives one event per episode.
    """

    def __init__(self, limits: SafetyLimits | None = None) -> None:
        self.limits = limits if limits is not None else SafetyLimits()
        self._latched = threading.Event()
        self._lock = threading.Lock()
        self._clipping: set[str] = set()
        self._pending: list[SafetyEvent] = []
        self._cause = ""

    @property
    def latched(self) -> bool:
        return self._latched.is_set()

    @property
    def cause(self) -> str:
        """Why the latch is set ("estop", "speed"), or "" when clear."""
        return self._cause if self.latched else ""

    def estop(self, t: float = 0.0, detail: str = "e-stop pressed") -> None:
        """Latch: every command is zero from now until :meth:`reset`."""
        with self._lock:
            if not self._latched.is_set():
                self._cause = "estop"
                self._pending.append(SafetyEvent("estop", detail, float(t)))
            self._latched.set()

    def trip(self, cause: str, detail: str, t: float = 0.0) -> None:
        """Protective stop for ``cause``: latch as :meth:`estop` does, with that cause."""
        with self._lock:
            if not self._latched.is_set():
                self._cause = cause
                self._pending.append(SafetyEvent(cause, detail, float(t)))
            self._latched.set()

    def reset(self) -> None:
        """Clear the latch. Never starts motion by itself."""
        with self._lock:
            self._latched.clear()
            self._cause = ""
            self._clipping.clear()

    def filter(
        self,
        commands: dict[str, float],
        *,
        t: float = 0.0,
        joint_speeds: npt.ArrayLike | None = None,
    ) -> tuple[dict[str, float], list[SafetyEvent]]:
        """Return the commands made safe and the events this call caused.

        Parameters
        ----------
        commands : dict
            ``*_us`` pulse widths and ``*_nm`` torques; other names pass
            unchanged unless latched (then every value is zero).
        t : float
            Time stamp for the events, s.
        joint_speeds : array_like, optional
            Current joint speeds, rad/s; any above the limit trips a protective
            stop (latched, cause ``"speed"``).
        """
        with self._lock:
            events = self._pending
            self._pending = []
            if joint_speeds is not None and not self._latched.is_set():
                # plain floats: numpy costs more than the check on a few joints
                flat = (
                    joint_speeds
                    if isinstance(joint_speeds, (tuple, list))
                    else np.ravel(joint_speeds).tolist()
                )
                limit = self.limits.max_joint_speed_rad_s
                over = [a for a in (abs(float(v)) for v in flat) if not a <= limit]  # NaN too
                if over:
                    worst = math.nan if any(a != a for a in over) else max(over)
                    self._latched.set()
                    self._cause = "speed"
                    events.append(
                        SafetyEvent(
                            "speed",
                            f"joint speed {worst:.2f} rad/s above "
                            f"{self.limits.max_joint_speed_rad_s:.2f} rad/s: protective stop",
                            float(t),
                        )
                    )
            if self._latched.is_set():
                return {name: 0.0 for name in commands}, events
            out: dict[str, float] = {}
            for name, value in commands.items():
                v = float(value)
                if name.endswith("_us"):
                    limit = self.limits.pulse_width_limit_us
                    safe = min(max(v, 0.0), limit) if math.isfinite(v) else 0.0
                    cause = "pulse_width_clipped"
                    unit = "us"
                elif name.endswith("_nm"):
                    limit = self.limits.max_joint_torque_nm
                    safe = min(max(v, -limit), limit) if math.isfinite(v) else 0.0
                    cause = "torque_clipped"
                    unit = "Nm"
                else:
                    out[name] = v
                    continue
                clipped = safe != v and not (name.endswith("_us") and v < 0.0)
                if clipped and name not in self._clipping:
                    self._clipping.add(name)
                    events.append(
                        SafetyEvent(cause, f"{name} {v:.1f} {unit} clipped to {safe:.1f}", float(t))
                    )
                elif not clipped:
                    self._clipping.discard(name)
                out[name] = safe
            return out, events


@dataclass(frozen=True)
class MotionLimits:
    """Limits on the movement of a robot's end point (paper 001, Sec. II-F).

    Parameters
    ----------
    workspace_min_m, workspace_max_m : (float, float)
        Corners of the allowed end-point box in the robot plane, m.
    max_path_deviation_m : float
        Largest distance from the planned path, m.
    max_speed_m_s : float
        Largest end-point speed, m/s.
    max_force_n : float
        Largest interaction force magnitude at the wrist, N.
    """

    workspace_min_m: tuple[float, float] = (-0.5, -1.0)
    workspace_max_m: tuple[float, float] = (0.5, -0.2)
    max_path_deviation_m: float = 0.03
    max_speed_m_s: float = 0.5
    max_force_n: float = 80.0

    def __post_init__(self) -> None:
        for name in ("max_path_deviation_m", "max_speed_m_s", "max_force_n"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        lo, hi = self.workspace_min_m, self.workspace_max_m
        if not (lo[0] < hi[0] and lo[1] < hi[1]):
            raise ValueError(f"workspace_min_m {lo} must lie below workspace_max_m {hi}")


def check_motion(
    limits: MotionLimits,
    *,
    position: tuple[float, float],
    path_deviation_m: float,
    speed_m_s: float,
    force_n: float,
) -> tuple[str, str] | None:
    """The first limit exceeded as ``(cause, detail)``, or ``None``.

    Causes: ``"workspace"``, ``"path_deviation"``, ``"speed"``, ``"force"``. A NaN
    in any input trips too (every comparison is written so that NaN fails it).
    """
    x, y = position
    lo, hi = limits.workspace_min_m, limits.workspace_max_m
    if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]):
        return "workspace", f"end point ({x:.3f}, {y:.3f}) m left the workspace: protective stop"
    if not abs(path_deviation_m) <= limits.max_path_deviation_m:
        return (
            "path_deviation",
            f"{100 * abs(path_deviation_m):.1f} cm from the path, limit "
            f"{100 * limits.max_path_deviation_m:.1f} cm: protective stop",
        )
    if not speed_m_s <= limits.max_speed_m_s:
        return (
            "speed",
            f"end-point speed {speed_m_s:.2f} m/s above {limits.max_speed_m_s:.2f} m/s: "
            "protective stop",
        )
    if not force_n <= limits.max_force_n:
        return (
            "force",
            f"interaction force {force_n:.1f} N above {limits.max_force_n:.1f} N: protective stop",
        )
    return None
