"""Patient bodies: create, update, read, list."""

from __future__ import annotations

from datetime import date, datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

Side = Literal["left", "right"]
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True)


class PatientCreate(BaseModel):
    model_config = _STRICT
    code: str = Field(
        min_length=1,
        max_length=40,
        pattern=r"^[A-Za-z0-9._-]+$",
        description="pseudonymous code, no names",
    )
    affected_side: Side
    birth_year: int | None = Field(default=None, ge=1900, le=2100)
    stroke_date: date | None = None
    upper_arm_length_m: float = Field(default=0.30, ge=0.15, le=0.50)
    forearm_length_m: float = Field(default=0.27, ge=0.15, le=0.45)

    @field_validator("stroke_date")
    @classmethod
    def _not_in_future(cls, v: date | None) -> date | None:
        if v is not None and v > date.today():
            raise ValueError("stroke_date is in the future")
        return v


class PatientUpdate(BaseModel):
    model_config = _STRICT
    affected_side: Side | None = None
    birth_year: int | None = Field(default=None, ge=1900, le=2100)
    stroke_date: date | None = None
    upper_arm_length_m: float | None = Field(default=None, ge=0.15, le=0.50)
    forearm_length_m: float | None = Field(default=None, ge=0.15, le=0.45)


class PatientRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    code: str
    affected_side: Side
    birth_year: int | None
    stroke_date: date | None
    upper_arm_length_m: float
    forearm_length_m: float
    created_at: datetime


class PatientList(BaseModel):
    data: list[PatientRead]
    count: int
