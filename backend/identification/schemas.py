"""Muscle model bodies."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict


class MuscleModelRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    patient_id: int
    muscle: str
    params: dict[str, float]
    vaf: float
    excitation: str
    fitted_at: datetime
    session_id: int | None


class MuscleModelList(BaseModel):
    data: list[MuscleModelRead]
    count: int
