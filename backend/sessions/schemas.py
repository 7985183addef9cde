"""Session, trial and control bodies."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from backend.sessions.lifecycle import SessionStatus

Pacing = Literal["live", "batch"]
Status = SessionStatus
Command = Literal["pause", "resume", "stop", "estop", "reset"]


class SessionCreate(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        json_schema_extra={
            "examples": [
                {
                    "patient_id": 1,
                    "kind": "planar_fes",
                    "pacing": "batch",
                    "protocol": {"trials": 10},
                }
            ]
        },
    )
    patient_id: int = Field(ge=1, le=2**31 - 1)
    kind: str = Field(min_length=1, max_length=40, description="station kind, see /api/protocols")
    pacing: Pacing = "live"
    protocol: dict[str, Any] = Field(
        default_factory=dict, description="validated by the kind's protocol schema"
    )


class SessionRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    patient_id: int
    kind: str
    pacing: Pacing
    protocol: dict[str, Any]
    status: Status
    trials_total: int
    trials_done: int
    current_trial: int | None
    viewer_url: str | None
    error_unit: str
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    worker_id: str | None
    lease_until: datetime | None
    detail: str | None
    active: bool = Field(description="not over yet: queued, or held by a session process")


class SessionList(BaseModel):
    data: list[SessionRead]
    count: int


class TrialRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    session_id: int
    index: int
    label: str
    rms_error: float
    error_unit: str
    joint_rms_error: dict[str, float]
    metrics: dict[str, float]
    duration_s: float
    started_at: datetime
    ended_at: datetime
    block: str = Field(
        description="where the trial sits in its plan: identification, start, assisted or end"
    )
    task: str = Field(description="the station's key of the trial's task")
    timing: dict[str, float] | None = Field(
        description="live trials: control-tick lateness (lateness_p50_ms, lateness_p99_ms, "
        "lateness_max_ms), missed_deadlines (ticks later than one period) and skipped_periods"
    )


class TrialSamples(BaseModel):
    """One trial's time series: ``columns[name][i]`` is sample ``i`` of column ``name``."""

    trial_id: int
    index: int
    schema_: dict[str, list[str]] = Field(alias="schema", description="name -> [unit, meaning]")
    n_samples: int
    stride: int = Field(description="every stride-th stored sample is returned")
    columns: dict[str, list[float]]

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class TrialList(BaseModel):
    data: list[TrialRead]
    count: int


class UnassistedTask(BaseModel):
    """One unassisted tracking task (no FES, no robot help) of a session's start or end block."""

    trial_index: int
    task: str = Field(description="the task's key, one of its kind's unassisted_tasks")
    title: str = Field(description="the task as its kind names it")
    rms_error: float


class UnassistedSession(BaseModel):
    """A session's unassisted tracking errors at its start and end (paper 003, Fig. 13)."""

    session_id: int
    kind: str
    status: Status
    created_at: datetime
    error_unit: str
    start: list[UnassistedTask]
    end: list[UnassistedTask]
    start_mean: float | None = Field(description="mean RMS error of the start block")
    end_mean: float | None = Field(description="mean RMS error of the end block")


class UnassistedList(BaseModel):
    data: list[UnassistedSession]
    count: int


class EventRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    session_id: int
    at: datetime
    kind: str
    detail: str


class EventList(BaseModel):
    data: list[EventRead]
    count: int


class ControlAck(BaseModel):
    """What came back from the command: the session process's answer, or the latch."""

    latched: bool = Field(
        False,
        description="held in the database for a session whose process does not take "
        "commands yet (queued: it ends stopped; starting: it begins held)",
    )
    commands: dict[str, float] | None = Field(
        None,
        description="e-stop: every stimulation and motor command on the plant, read back "
        "after zeroing",
    )
    zeroed_at: float | None = Field(
        None, description="e-stop: Unix time at which the read-back was all zero; null if not"
    )
    received_at: float | None = Field(
        None, description="Unix time at which the session process received the command"
    )
    via: Literal["redis", "endpoint"] | None = Field(
        None,
        description="how the command reached the session process: Redis (scaled), or its "
        "authenticated endpoint (embedded, or scaled with Redis down)",
    )
    audit: Literal["written", "queued"] | None = Field(
        None,
        description="e-stop: its audit row was written after delivery, or (database down) "
        "is held in memory and written when the database returns",
    )


class SessionControlRead(SessionRead):
    """The session after the command, and the acknowledgement."""

    ack: ControlAck


class ControlRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"examples": [{"command": "pause"}]}
    )
    command: Command


class QuantityInfo(BaseModel):
    """A number a station kind emits: a trial metric, a command or a telemetry channel."""

    name: str
    unit: str
    label: str
    meaning: str
    role: str = Field(description="what a report reads it as; empty for none")


class SampleColumnInfo(BaseModel):
    name: str
    unit: str
    meaning: str


class UnassistedTaskInfo(BaseModel):
    task: str
    title: str


class ProtocolInfo(BaseModel):
    """A station kind as it declares itself: its protocol and everything it emits."""

    kind: str
    title: str
    json_schema: dict[str, Any]
    defaults: dict[str, Any]
    error_unit: str
    metrics: list[QuantityInfo]
    commands: list[QuantityInfo]
    telemetry: list[QuantityInfo]
    samples: list[SampleColumnInfo]
    unassisted_tasks: list[UnassistedTaskInfo]
    muscles: list[str]


class ProtocolCatalog(BaseModel):
    data: list[ProtocolInfo]


class PresetInfo(BaseModel):
    """A clinical preset: a named starting protocol (the fields it sets)."""

    name: str
    title: str
    protocol: dict[str, Any]


class StationPresets(BaseModel):
    """A station kind's presets and which of its protocol fields a therapist sets."""

    kind: str
    clinical_fields: list[str]
    simulation_fields: list[str]
    presets: list[PresetInfo]


class PresetCatalog(BaseModel):
    data: list[StationPresets]
