"""Assessment bodies: entry, correction, read, history, and the item catalogue."""

from __future__ import annotations

from datetime import date, datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt, field_validator

InstrumentName = Literal["fmaue", "arat"]
Phase = Literal["baseline", "interim", "discharge", "follow_up"]
Arm = Literal["left", "right"]
ItemKey = Annotated[str, Field(min_length=1, max_length=80)]
Items = Annotated[
    dict[ItemKey, StrictInt | None],
    Field(
        max_length=60,
        description="item key -> score; the server checks allowed values and computes totals. "
        "ARAT: items implied by Lyle's shortcut may be left out.",
    ),
]
#: ISO date strings arrive as JSON text; every other field is strict
LaxDate = Annotated[date, Field(strict=False)]
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True, strict=True)


def _not_in_future(v: date) -> date:
    if v > date.today():
        raise ValueError("assessed_on is in the future")
    return v


class AssessmentCreate(BaseModel):
    model_config = ConfigDict(
        **_STRICT,
        json_schema_extra={
            "examples": [
                {
                    "instrument": "arat",
                    "assessed_on": "2026-12-01",
                    "assessor": "AB",
                    "phase": "baseline",
                    "arm": "left",
                    "items": {
                        "grasp.block_10cm": 3,
                        "grip.pour_water": 3,
                        "pinch.ball_bearing_ring_finger": 3,
                        "gross.hand_behind_head": 3,
                    },
                    "notes": "every subtest's hardest item passed: the rest score 3",
                }
            ]
        },
    )
    instrument: InstrumentName
    assessed_on: LaxDate
    assessor: str = Field(min_length=1, max_length=120, description="who assessed (initials)")
    phase: Phase
    arm: Arm
    items: Items
    notes: str = Field(default="", max_length=5000)

    _date = field_validator("assessed_on")(_not_in_future)


class AssessmentCorrection(BaseModel):
    """A full new version of the assessment and why it was corrected."""

    model_config = _STRICT
    assessed_on: LaxDate
    assessor: str = Field(min_length=1, max_length=120)
    phase: Phase
    arm: Arm
    items: Items
    notes: str = Field(default="", max_length=5000)
    reason: str = Field(min_length=3, max_length=2000, description="why the values changed")

    _date = field_validator("assessed_on")(_not_in_future)


class AssessmentRead(BaseModel):
    id: int
    patient_id: int
    instrument: InstrumentName
    version: int
    assessed_on: LaxDate
    assessor: str
    phase: Phase
    arm: Arm
    items: dict[str, int]
    implied_items: list[str] = Field(description="filled by the ARAT shortcut or the A.V rule")
    subtotals: dict[str, int]
    total: int
    max_total: int
    notes: str | None
    created_at: datetime
    changed_at: datetime
    changed_by_email: str | None


class AssessmentList(BaseModel):
    data: list[AssessmentRead]
    count: int


class Change(BaseModel):
    field: str
    old: Any = None
    new: Any = None


class VersionRead(BaseModel):
    version: int
    assessed_on: LaxDate
    assessor: str
    phase: Phase
    arm: Arm
    items: dict[str, int]
    subtotals: dict[str, int]
    total: int
    notes: str | None
    reason: str
    changed_at: datetime
    changed_by_email: str | None
    changes: list[Change] = Field(description="what differs from the previous version")


class VersionList(BaseModel):
    data: list[VersionRead]
    count: int


class ItemInfo(BaseModel):
    key: str
    label: str
    allowed: list[int]
    group: str


class InstrumentInfo(BaseModel):
    instrument: InstrumentName
    title: str
    max_total: int
    mcid: float = Field(description="minimal clinically important difference, points")
    groups: dict[str, str]
    group_max: dict[str, int]
    items: list[ItemInfo]


class InstrumentCatalog(BaseModel):
    data: list[InstrumentInfo]
