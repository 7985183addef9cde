"""Audit trail bodies."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict


class AuditRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    seq: int
    at: datetime
    user_id: int | None
    user_email: str | None
    action: str
    object_type: str
    object_id: str | None
    site_id: int | None
    old: dict[str, Any] | None
    new: dict[str, Any] | None
    detail: str
    hash: str


class AuditList(BaseModel):
    data: list[AuditRead]
    count: int
