"""Study bodies: create, read (with progress), control, results."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from backend.patients.schemas import PopulationOverrides, PopulationPreset, PopulationSeed

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True, strict=True)

ArmName = Annotated[str, Field(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9 _.+-]+$")]


class StudyArm(BaseModel):
    model_config = _STRICT
    name: ArmName
    kind: str = Field(min_length=1, max_length=40, description="a registered station kind")
    protocol: dict[str, Any] = Field(
        default_factory=dict, description="the kind's protocol (GET /api/protocols/{kind})"
    )


class StudyPopulation(BaseModel):
    model_config = _STRICT
    preset: PopulationPreset
    seed: PopulationSeed
    overrides: PopulationOverrides = Field(default_factory=dict)


class StudyCreate(BaseModel):
    model_config = ConfigDict(
        **_STRICT,
        json_schema_extra={
            "examples": [
                {
                    "name": "Phase-lead vs Newton",
                    "population": {"preset": "chronic_stroke", "seed": 7, "overrides": {}},
                    "n_patients": 20,
                    "arms": [
                        {"name": "phase lead", "kind": "exo3d_fes", "protocol": {"trials": 4}},
                        {
                            "name": "newton",
                            "kind": "exo3d_fes",
                            "protocol": {"trials": 4, "algorithm": "newton"},
                        },
                    ],
                    "sessions_per_patient": 6,
                    "outcomes": ["unassisted_error", "fmaue", "arat"],
                }
            ]
        },
    )
    name: str = Field(min_length=1, max_length=120)
    site_id: int | None = Field(
        default=None, ge=1, le=2**31 - 1, description="default: the researcher's own site"
    )
    population: StudyPopulation
    n_patients: int = Field(ge=2, le=500)
    arms: list[StudyArm] = Field(min_length=1, max_length=6)
    sessions_per_patient: int = Field(ge=1, le=60)
    outcomes: list[str] = Field(
        min_length=1,
        max_length=20,
        description="unassisted_error, fmaue, arat, or metrics every arm's kind declares",
    )


StudyStatus = Literal["running", "paused", "cancelled", "completed"]


class StudyProgress(BaseModel):
    sessions_total: int
    sessions_done: int
    sessions_active: int
    sessions_failed: int
    rate_sessions_per_s: float | None
    eta_s: float | None


class StudyPatientRead(BaseModel):
    patient_id: int
    number: int
    arm: str
    sessions_done: int


class StudyRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    site_id: int
    status: StudyStatus
    population_preset: str
    population_overrides: dict[str, Any]
    seed: int
    n_patients: int
    arms: list[StudyArm]
    sessions_per_patient: int
    outcomes: list[str]
    created_at: datetime
    finished_at: datetime | None
    progress: StudyProgress
    patients: list[StudyPatientRead]


class StudyList(BaseModel):
    items: list[StudyRead]
    total: int


class StudyControl(BaseModel):
    model_config = _STRICT
    command: Literal["pause", "resume", "cancel"]


class OutcomeSummary(BaseModel):
    arm: str
    outcome: str
    unit: str
    session: int = Field(description="0 = baseline")
    n: int
    mean: float | None
    sd: float | None
    ci_low: float | None
    ci_high: float | None


class Comparison(BaseModel):
    outcome: str
    unit: str
    measure: Literal["last_session", "change_from_baseline"]
    arm: str
    reference: str
    difference: float | None
    ci_low: float | None
    ci_high: float | None
    statistic: float | None
    p_value: float | None
    test: str
    n_arm: int
    n_reference: int


class StudyResults(BaseModel):
    study_id: int
    status: StudyStatus
    complete: bool
    sessions_per_patient: int
    summaries: list[OutcomeSummary]
    comparisons: list[Comparison]
