"""The station interface: what a session process drives, one control period at a time.

A station owns a MuJoCo plant, a virtual patient and its controllers. The session
process (``backend.worker.session_process``) calls, per trial::

    station.begin_trial(index)
    while not station.trial_finished:
        tick = station.tick()          # exactly one control period
    result = station.end_trial()       # metrics + samples; updates ILC memory

and, from any thread, ``station.estop()`` which must zero every stimulation and
motor command at once (the plant's ``ctrl`` is cleared in the call itself and
stays cleared by the safety supervisor until ``reset_estop()``).

Optional hooks (defaults on :class:`Station`; a station overrides what it uses):

- ``make_station(..., context=...)``: what the application knows about the
  patient beyond the arm, e.g. ``{"muscle_model": {"params": {...},
  "age_days": 3.0}, "recovery": {...}}``; stations ignore keys they do not use.
- :attr:`Station.planned_trials`: how many trials the station will run this
  session when that is not the protocol's ``trials`` (e.g. identification and
  unassisted trials around the assisted ones); the session process uses it for
  ``trials_total`` once the station is built.
- :attr:`Station.identified_model`: set after an identification trial
  (``TrialResult.label == "identification"``) to the fitted model, a JSON-able
  dict with at least ``muscle``, ``params`` and ``vaf_percent``; the session
  process stores it for the patient.
- :attr:`Station.recovery_state`: the virtual patient's recovery (JSON-able),
  stored per patient and kind after each trial and passed back as
  ``context["recovery"]`` to the next session.

Nothing here knows about the web application.
"""

from __future__ import annotations

import abc
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "BodyPose",
    "SafetyEvent",
    "Station",
    "Tick",
    "TrialResult",
    "body_poses_of",
    "run_trial",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SafetyEvent:
    """A safety trip or limit action, reported as a session event (never a crash)."""

    cause: str  # "estop" | "pulse_width_clipped" | "torque_clipped" | "speed" | "workspace" | ...
    detail: str
    t: float


@dataclass(frozen=True)
class Tick:
    """What happened in one control period."""

    t: float  # time since trial start, s
    phase: str  # "wait" | "move" | "hold"
    error: float  # current tracking error in the station's ``error_unit``
    commands: dict[str, float]  # e.g. {"pw_deltoid_us": ..., "pw_triceps_us": ...}
    events: list[SafetyEvent] = field(default_factory=list)


@dataclass(frozen=True)
class TrialResult:
    """A finished trial: scalar metrics and the per-sample time series."""

    index: int
    rms_error: float  # headline error in ``Station.error_unit``
    joint_rms_error: dict[str, float]  # per joint, same unit
    metrics: dict[str, float]  # every other scalar metric, names with unit suffixes
    samples: dict[str, FloatArray]  # columns documented in ``Station.sample_schema``
    duration_s: float
    #: what the trial was, e.g. "assisted", "unassisted", "identification"
    label: str = "assisted"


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


class Station(abc.ABC):
    """One simulated rehabilitation station. Subclasses: see ``sim.stations``."""

    kind: str
    control_period_s: float
    error_unit: str
    #: column name -> (unit, description); the schema of ``TrialResult.samples``
    sample_schema: dict[str, tuple[str, str]]

    # ---- optional hooks (see the module docstring) ----
    @property
    def planned_trials(self) -> int | None:
        """Trials this session will run, or ``None`` for the protocol's ``trials``."""
        return None

    @property
    def identified_model(self) -> dict[str, Any] | None:
        """The model fitted by the last identification trial, for the application to store."""
        return None

    @property
    def recovery_state(self) -> dict[str, Any] | None:
        """The virtual patient's recovery now (JSON-able), for the next session."""
        return None

    @abc.abstractmethod
    def begin_trial(self, index: int) -> None: ...

    @abc.abstractmethod
    def tick(self) -> Tick: ...

    @property
    @abc.abstractmethod
    def trial_finished(self) -> bool: ...

    @property
    @abc.abstractmethod
    def trial_duration_s(self) -> float: ...

    @abc.abstractmethod
    def end_trial(self) -> TrialResult: ...

    @abc.abstractmethod
    def abort_trial(self) -> None:
        """Discard the trial in progress; the ILC memory is left as it was."""

    @abc.abstractmethod
    def estop(self) -> None:
        """Latch the e-stop and zero every command now (thread-safe)."""

    @abc.abstractmethod
    def reset_estop(self) -> None:
        """Clear the latch. Never starts motion by itself."""

    @property
    @abc.abstractmethod
    def estopped(self) -> bool: ...

    @abc.abstractmethod
    def commands_zeroed(self) -> bool:
        """True when every stimulation and motor command applied to the plant is zero."""

    @abc.abstractmethod
    def get_state(self) -> dict[str, FloatArray]:
        """Learning memory (ILC feedforward etc.) as named arrays, for resume."""

    @abc.abstractmethod
    def set_state(self, state: dict[str, FloatArray]) -> None: ...

    @abc.abstractmethod
    def body_poses(self) -> list[BodyPose]: ...

    @abc.abstractmethod
    def reference_position(self) -> FloatArray:
        """Where the reference sphere is now (world frame, m)."""

    @abc.abstractmethod
    def pose_from_samples(self, samples: dict[str, FloatArray], i: int) -> list[BodyPose]:
        """Body poses at stored sample ``i`` of a trial (for replays).

        ``samples`` are the columns of ``TrialResult.samples`` (``sample_schema``).
        A station sets its plant from the stored joint columns and
        returns ``body_poses()``; it may use its own ``MjData``, so never call this on
        a station that is running a trial.
        """


def run_trial(station: Station, index: int) -> tuple[TrialResult, list[SafetyEvent]]:
    """Run one trial as the session process does; return it and its safety events."""
    station.begin_trial(index)
    events: list[SafetyEvent] = []
    while not station.trial_finished:
        events.extend(station.tick().events)
    return station.end_trial(), events
