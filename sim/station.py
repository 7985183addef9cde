"""The station contract: what every station shares, and what each one writes itself.

A station owns a MuJoCo plant, a virtual patient and its controllers. It runs a
session as a fixed *plan* of trials (:class:`TrialPlan`, one per trial, decided at
construction). :func:`sim.runner.run_session` drives it, one control period at a
time::

    station.begin_trial(index)
    while not station.trial_finished:
        tick = station.tick()          # exactly one control period
    result = station.end_trial()       # metrics + samples; updates the learning memory

and any thread may call ``station.estop()``, which zeroes every stimulation and
motor command at once: the plant's commands are cleared in the call itself, under
the same lock as a control tick, and the safety supervisor keeps them cleared
until ``reset_estop()``.

:class:`BaseStation` owns the tick lock, the e-stop latch and the abort, the trial
bookkeeping and the plan, the learning-memory round trip and the body poses for
the viewer and the replay. A station writes only its physics, its controllers and
its metrics, in the underscore hooks:

- ``_begin(plan)``, ``_tick() -> Tick``, ``_end(plan) -> TrialResult`` for a trial;
- ``_zero_commands()`` and ``applied_commands()`` for the e-stop (called under the
  tick lock);
- ``_get_memory()`` / ``_set_memory(state)`` for its learning memory, and
  ``_warm_start_memory(state)`` for what of it a later session starts from;
- ``_pose_at(data, samples, i)`` (and optionally ``_pose_kinematics(data)``) for
  poses.

What a kind emits (metrics, telemetry, commands, sample columns, unassisted
trials, muscles) is declared once in its :class:`sim.kinds.StationKind`.

Nothing here knows about the web application.
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import mujoco
import numpy as np
import numpy.typing as npt

from sim.safety import SafetyEvent, SafetySupervisor

__all__ = [
    "BLOCKS",
    "REFERENCE_PREFIX",
    "WARM_START_CONTEXT_KEY",
    "WARM_START_REFERENCE_TOLERANCE_RAD",
    "BaseStation",
    "BodyPose",
    "SafetyEvent",
    "Tick",
    "TrialPlan",
    "TrialResult",
    "body_poses_of",
    "carried_input",
    "run_trial",
    "warm_start_from_context",
]

FloatArray = npt.NDArray[np.float64]

#: the key of a station's context that carries an earlier session's :meth:`get_state`
#: (the application's choice of session: the patient's last one of the kind with trials)
WARM_START_CONTEXT_KEY = "ilc_memory"
#: how far a task's reference may differ, sample by sample, from the one the learned input
#: was learned on and still be "the same task", rad: a population patient's workspace (and
#: with it the exoskeleton's reference) moves by 0.004-0.02 rad from one session to the next
#: as the patient recovers; another task differs by tenths of a radian
WARM_START_REFERENCE_TOLERANCE_RAD = 0.05
#: the prefix of the memory arrays that name the reference each task's input belongs to
REFERENCE_PREFIX = "ilc_reference_"

#: where a trial sits in its session: an identification test, the unassisted tracking
#: tests at the start and the end, and the trials in between
BLOCKS: tuple[str, ...] = ("identification", "start", "assisted", "end")


@dataclass(frozen=True)
class TrialPlan:
    """What one trial of a session is: the one shape of every station's plan.

    Parameters
    ----------
    label : str
        What the trial is (``assisted``, ``unassisted``, ``identification``, or a
        kind's own word such as ``passive``); stored with the trial.
    block : str
        One of :data:`BLOCKS`.
    task : str
        The station's key of the task (e.g. ``a20_slow``); unassisted trials use
        the keys their kind declares in ``StationKind.unassisted_tasks``.
    params : mapping
        The station's own description of the task (angle, speed, reach, ...).
    """

    label: str
    block: str = "assisted"
    task: str = ""
    params: Mapping[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.block not in BLOCKS:
            raise ValueError(f"block must be one of {BLOCKS}, got {self.block!r}")


class Tick:
    """What happened in one control period.

    ``commands`` are what the station applied to the plant (pulse widths, motor
    torques); ``telemetry`` is everything else worth showing live (forces, joint
    errors, positions). Both are named with unit suffixes and declared by the kind.

    A station may pass ``frame``, a function of no arguments that returns the
    telemetry dict, instead of ``telemetry``: the frame is then built only when
    someone reads :attr:`telemetry` (a live session publishing it), once, and a
    batch run that never reads it never builds it.
    """

    __slots__ = ("_frame", "_telemetry", "commands", "error", "events", "phase", "t")

    def __init__(
        self,
        t: float,
        phase: str,
        error: float,
        commands: dict[str, float],
        events: list[SafetyEvent] | None = None,
        telemetry: dict[str, float] | None = None,
        *,
        frame: Callable[[], dict[str, float]] | None = None,
    ) -> None:
        self.t = t  # time since trial start, s
        self.phase = phase  # "wait" | "move" | "hold"
        self.error = error  # current tracking error in the station's ``error_unit``
        self.commands = commands
        self.events: list[SafetyEvent] = events if events is not None else []
        self._telemetry = telemetry if telemetry is not None or frame is not None else {}
        self._frame = frame

    @property
    def telemetry(self) -> dict[str, float]:
        """The telemetry of this period (built on first read when the station gave a frame)."""
        if self._telemetry is None:
            assert self._frame is not None
            self._telemetry = self._frame()
            self._frame = None
        return self._telemetry

    @property
    def telemetry_built(self) -> bool:
        """True once the telemetry dict exists (given, or built by a read)."""
        return self._telemetry is not None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Tick):
            return NotImplemented
        return (self.t, self.phase, self.error, self.commands, self.events, self.telemetry) == (
            other.t,
            other.phase,
            other.error,
            other.commands,
            other.events,
            other.telemetry,
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"Tick(t={self.t!r}, phase={self.phase!r}, error={self.error!r}, "
            f"commands={self.commands!r}, events={self.events!r})"
        )


@dataclass(frozen=True)
class TrialResult:
    """A finished trial: scalar metrics and the per-sample time series."""

    index: int
    rms_error: float  # headline error in ``error_unit``
    joint_rms_error: dict[str, float]  # per joint, same unit
    metrics: dict[str, float]  # every other scalar metric, declared by the kind
    samples: dict[str, FloatArray]  # columns documented in ``sample_schema``
    duration_s: float
    #: what the trial was, e.g. "assisted", "unassisted", "identification"
    label: str = "assisted"
    #: the plan's block and task key (see :class:`TrialPlan`)
    block: str = "assisted"
    task: str = ""


@dataclass(frozen=True)
class BodyPose:
    name: str
    position: FloatArray  # (3,) m, world frame
    wxyz: FloatArray  # (4,) unit quaternion


def body_poses_of(model: Any, data: Any, bodies: Iterable[int]) -> list[BodyPose]:
    """World poses of ``bodies`` (MuJoCo body ids) after kinematics in ``data``, copied."""
    return [
        BodyPose(
            name=model.body(b).name,
            position=np.array(data.xpos[b], dtype=np.float64),
            wxyz=np.array(data.xquat[b], dtype=np.float64),
        )
        for b in bodies
    ]


class BaseStation(abc.ABC):
    """One simulated rehabilitation station. Subclasses: see ``sim.stations``.

    Parameters
    ----------
    protocol : sim.protocol.BaseProtocol
        The session's protocol.
    supervisor : SafetySupervisor
        The station's limits and e-stop latch (:mod:`sim.safety`).
    plan : list of TrialPlan
        Every trial of the session, in order.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The plant (public so a viewer can read its geoms).
    pose_bodies : list of int
        The bodies whose poses the viewer and the replay show.
    """

    kind: ClassVar[str]
    control_period_s: ClassVar[float]
    error_unit: ClassVar[str]
    #: column name -> (unit, description); the schema of ``TrialResult.samples``
    sample_schema: ClassVar[dict[str, tuple[str, str]]]

    model: Any
    data: Any
    pose_bodies: list[int]

    def __init__(
        self, *, protocol: Any, supervisor: SafetySupervisor, plan: list[TrialPlan]
    ) -> None:
        if not plan:
            raise ValueError("a session plan needs at least one trial")
        self.protocol = protocol
        self.supervisor = supervisor
        self.plan = list(plan)
        self._lock = threading.Lock()
        self._current = self.plan[0]
        self._n = 0  # control periods of the trial in progress
        self._i = 0  # control periods done
        self._index = -1
        self._active = False
        self._tripped = False
        self._finish_now = False
        self._replay: Any = None
        #: what the learning starts from, one sentence per task (:meth:`warm_start`); set by
        #: a station that learns, for the application to record with the session
        self.warm_start_notes: list[str] = []

    # ---------------------------------------------------------------- optional hooks
    @property
    def identified_model(self) -> dict[str, Any] | None:
        """The model fitted by the last identification trial (JSON-able), to store."""
        return None

    @property
    def recovery_state(self) -> dict[str, Any] | None:
        """The virtual patient's recovery now (JSON-able), for the next session."""
        return None

    def add_scene_items(self, scene: Any) -> None:  # noqa: B027 (an optional hook)
        """Static extras for the 3-D view (a planned path, reference lines)."""

    def start_poses(self) -> list[BodyPose] | None:
        """Poses of the start pose, for the patient's reset ghost; None for no ghost."""
        return None

    def score_text(self) -> str | None:
        """A score for the patient after a trial, or None."""
        return None

    # ---------------------------------------------------------------- the plan
    @property
    def planned_trials(self) -> int:
        """Trials this session runs: the length of its plan."""
        return len(self.plan)

    @property
    def current_plan(self) -> TrialPlan:
        """The plan of the trial in progress (or the last one)."""
        return self._current

    @property
    def trial_index(self) -> int:
        """Index of the trial in progress (or the last one), -1 before any."""
        return self._index

    # ---------------------------------------------------------------- a trial
    def begin_trial(self, index: int) -> None:
        if not 0 <= index < len(self.plan):
            raise ValueError(f"trial {index} is outside the plan of {len(self.plan)} trials")
        self._current = self.plan[index]
        self._index = int(index)
        self._begin(self._current)
        self._i = 0
        self._active = True
        self._finish_now = False
        self._tripped = self.supervisor.latched

    def tick(self) -> Tick:
        if not self._active:
            raise RuntimeError("tick() before begin_trial()")
        if self.trial_finished:
            raise RuntimeError("trial already finished")
        return self._tick()

    @property
    def trial_finished(self) -> bool:
        return self._active and (self._finish_now or self._trial_over())

    def finish_early(self) -> None:
        """End the trial in progress now (after a protective stop) so it can be scored."""
        if self._active:
            self._finish_now = True

    @property
    def trial_duration_s(self) -> float:
        """Planned duration of the trial in progress, s."""
        return float(self._n * self.control_period_s)

    def end_trial(self) -> TrialResult:
        if not self.trial_finished:
            raise RuntimeError("end_trial() before the trial finished")
        self._active = False
        plan = self._current
        result = self._end(plan)
        return replace(
            result, index=self._index, label=plan.label, block=plan.block, task=plan.task
        )

    def abort_trial(self) -> None:
        """Discard the trial in progress; the learning memory is left as it was."""
        self._active = False
        self._i = 0
        with self._lock:
            self._zero_commands()
            self.supervisor.filter({})  # its pending events (an e-stop) go with it
        self._after_abort()

    def _trial_over(self) -> bool:
        return self._i >= self._n

    def _after_abort(self) -> None:  # noqa: B027 (an optional hook)
        """What a station clears beyond its commands when a trial is discarded."""

    @abc.abstractmethod
    def _begin(self, plan: TrialPlan) -> None:
        """Set the plant and the controllers up for trial ``self._index``; set ``_n``."""

    @abc.abstractmethod
    def _tick(self) -> Tick:
        """One control period; apply commands under ``self._lock``, then step."""

    @abc.abstractmethod
    def _end(self, plan: TrialPlan) -> TrialResult:
        """Score the trial (and learn from it when it was not tripped)."""

    # ---------------------------------------------------------------- safety
    def estop(self) -> None:
        """Latch the e-stop and zero every command now (thread-safe)."""
        with self._lock:
            self.supervisor.estop(float(self._i * self.control_period_s))
            self._zero_commands()
            self._tripped = self._tripped or self._active

    def reset_estop(self) -> None:
        """Clear the latch. Never starts motion by itself."""
        self.supervisor.reset()

    @property
    def estopped(self) -> bool:
        return self.supervisor.latched

    def commands_zeroed(self) -> bool:
        """True when every stimulation and motor command applied to the plant is zero."""
        with self._lock:
            return all(v == 0.0 for v in self.applied_commands().values())

    def read_back_commands(self) -> dict[str, float]:
        """The commands applied to the plant now, read under the tick lock."""
        with self._lock:
            return dict(self.applied_commands())

    @abc.abstractmethod
    def applied_commands(self) -> dict[str, float]:
        """Every stimulation and motor command on the plant now (call under the lock)."""

    @abc.abstractmethod
    def _zero_commands(self) -> None:
        """Zero every stimulation and motor command on the plant (under the lock)."""

    # ---------------------------------------------------------------- memory
    def get_state(self) -> dict[str, FloatArray]:
        """Learning memory (ILC feedforward etc.) as named arrays, for resume."""
        return {k: np.array(v, dtype=np.float64) for k, v in self._get_memory().items()}

    def set_state(self, state: Mapping[str, npt.ArrayLike]) -> None:
        """Restore what :meth:`get_state` gave; refuses arrays that are not finite."""
        self._set_memory(_finite_arrays(state))

    def warm_start(self, state: Mapping[str, npt.ArrayLike]) -> list[str]:
        """Start this session's learning from what :meth:`get_state` gave in an earlier one.

        Unlike :meth:`set_state` (a resume of the same session), only the learned input
        of each task whose reference is the same as today's carries over: not the plan,
        the trial count, the muscles' fatigue or anything the safety supervisor holds.
        Returns one sentence per task saying whether it carried over and, if not, why
        (the application records them). Refuses arrays that are not finite.
        """
        return self._warm_start_memory(_finite_arrays(state))

    def _get_memory(self) -> dict[str, FloatArray]:
        return {}

    def _set_memory(self, state: dict[str, FloatArray]) -> None:  # noqa: B027 (an optional hook)
        """A station without learning memory starts every trial afresh."""

    def _warm_start_memory(self, state: dict[str, FloatArray]) -> list[str]:
        """A station without learning memory has nothing to carry across sessions."""
        return []

    # ---------------------------------------------------------------- poses
    def body_poses(self) -> list[BodyPose]:
        """Poses of :attr:`pose_bodies` now."""
        self._pose_kinematics(self.data)
        return body_poses_of(self.model, self.data, self.pose_bodies)

    def pose_from_samples(self, samples: Mapping[str, FloatArray], i: int) -> list[BodyPose]:
        """Body poses at stored sample ``i`` of a trial (replays), on a data of their own.

        ``samples`` are the columns of ``TrialResult.samples``; a missing column
        raises ``KeyError``.
        """
        if self._replay is None:
            self._replay = mujoco.MjData(self.model)
        self._pose_at(self._replay, samples, i)
        self._pose_kinematics(self._replay)
        return body_poses_of(self.model, self._replay, self.pose_bodies)

    def _pose_kinematics(self, data: Any) -> None:  # noqa: B027 (an optional hook)
        """Bring ``data``'s body poses up to date (default: they already are)."""

    @abc.abstractmethod
    def _pose_at(self, data: Any, samples: Mapping[str, FloatArray], i: int) -> None:
        """Set ``data`` to the pose of stored sample ``i``, kinematics included."""

    @abc.abstractmethod
    def reference_position(self) -> FloatArray:
        """Where the reference sphere is now (world frame, m)."""


def _finite_arrays(state: Mapping[str, npt.ArrayLike]) -> dict[str, FloatArray]:
    """``state`` as float arrays (copies); a value that is not finite is refused."""
    arrays: dict[str, FloatArray] = {}
    for name, value in state.items():
        arr = np.array(value, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
        arrays[name] = arr
    return arrays


def warm_start_from_context(
    station: BaseStation, context: Mapping[str, Any], *, enabled: bool, tasks: Iterable[str]
) -> list[str]:
    """Start ``station``'s learning from the earlier session its context carries, if asked.

    ``tasks`` are the keys of the tasks the session trains (for the notes when nothing
    carries over). Returns one sentence per task (see :meth:`BaseStation.warm_start`).
    """
    names = ", ".join(tasks)
    if not enabled:
        return [f"ILC cold start on {names}: ilc_warm_start is off"]
    previous = context.get(WARM_START_CONTEXT_KEY)
    if not previous:
        return [f"ILC cold start on {names}: no earlier session's learned input was given"]
    return station.warm_start(previous)


def carried_input(
    task: str,
    state: Mapping[str, FloatArray],
    v_name: str,
    reference: FloatArray,
    max_shift: float,
) -> tuple[FloatArray | None, str]:
    """Today's ILC input of ``task`` from an earlier session's memory, and why (or why not).

    The input carries over when the memory names the reference it was learned on
    (``REFERENCE_PREFIX + task``) and that reference has today's samples and lies within
    :data:`WARM_START_REFERENCE_TOLERANCE_RAD` of ``reference``. What carries over is the
    learned shift ``v - reference`` (clipped to ``max_shift``), put on today's reference:
    the stimulation the ILC learned, not yesterday's small drift of the workspace.
    Returns (None, why) when it does not carry over.
    """
    cold = f"ILC cold start on {task}: "
    v = state.get(v_name)
    previous = state.get(REFERENCE_PREFIX + task)
    if v is None or previous is None:
        trained = sorted(
            k.removeprefix(REFERENCE_PREFIX) for k in state if k.startswith(REFERENCE_PREFIX)
        )
        if not trained:
            return None, cold + "the earlier session's memory names no task reference"
        return None, cold + "the earlier session trained another task (" + ", ".join(trained) + ")"
    if previous.shape != reference.shape or v.shape != reference.shape:
        return None, cold + (
            f"the earlier session's reference had {previous.shape[0]} samples, "
            f"today's has {reference.shape[0]}"
        )
    drift = float(np.max(np.abs(reference - previous))) if reference.size else 0.0
    if drift > WARM_START_REFERENCE_TOLERANCE_RAD:
        return None, cold + (
            f"the earlier session's reference differs from today's by up to {drift:.3f} rad "
            f"(more than {WARM_START_REFERENCE_TOLERANCE_RAD:g})"
        )
    shift = np.clip(v - previous, -max_shift, max_shift)
    largest = float(np.max(np.abs(shift))) if shift.size else 0.0
    return reference + shift, (
        f"ILC warm start on {task}: the earlier session's learned input carried over "
        f"(largest reference shift {largest:.3f} rad; its reference within {drift:.3f} rad "
        "of today's)"
    )


def run_trial(station: BaseStation, index: int) -> tuple[TrialResult, list[SafetyEvent]]:
    """Run one trial unpaced (through :func:`sim.runner.run_session`); it and its events."""
    from sim.runner import BatchSink, run_session

    sink = BatchSink()
    run_session(station, sink, start=index, stop=index + 1)
    return sink.results[-1], sink.events[-1]
