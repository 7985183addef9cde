"""Site bodies."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True, strict=True)


class SiteCreate(BaseModel):
    model_config = _STRICT
    code: str = Field(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9._-]+$")
    name: str = Field(min_length=1, max_length=200)


class SiteUpdate(BaseModel):
    model_config = _STRICT
    name: str = Field(min_length=1, max_length=200)


class SiteRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    code: str
    name: str
    created_at: datetime


class SiteList(BaseModel):
    data: list[SiteRead]
    count: int
