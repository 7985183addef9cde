"""Site bodies."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from backend.sites.time_zones import valid_time_zone

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True, strict=True)

TimeZone = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        description="IANA time zone (e.g. Europe/Berlin): session days and report dates",
        examples=["Europe/Berlin"],
    ),
    AfterValidator(valid_time_zone),
]


class SiteCreate(BaseModel):
    model_config = ConfigDict(
        **_STRICT,
        json_schema_extra={
            "examples": [
                {
                    "code": "BERN-1",
                    "name": "Rehabilitation clinic Bern",
                    "time_zone": "Europe/Zurich",
                }
            ]
        },
    )
    code: str = Field(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9._-]+$")
    name: str = Field(min_length=1, max_length=200)
    time_zone: TimeZone | None = Field(
        default=None, description="IANA time zone; default REHAB_SITE_TIME_ZONE, else UTC"
    )


class SiteUpdate(BaseModel):
    model_config = _STRICT
    name: str | None = Field(default=None, min_length=1, max_length=200)
    time_zone: TimeZone | None = None

    @model_validator(mode="after")
    def _changes_something(self) -> SiteUpdate:
        if self.name is None and self.time_zone is None:
            raise ValueError("give a name or a time_zone")
        return self


class SiteRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    code: str
    name: str
    time_zone: str = Field(description="IANA time zone of the site's days and dates")
    created_at: datetime


class SiteList(BaseModel):
    data: list[SiteRead]
    count: int
