"""Request and response bodies of the auth and user routes."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

Role = Literal["admin", "therapist", "researcher"]
#: a site id as the database stores it (a larger number is a 422, never an overflow)
SiteIdItem = Annotated[int, Field(ge=1, le=2**31 - 1)]
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True, strict=True)


class LoginRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"email": "therapist@example.org", "password": "correct-horse-battery-staple"}
            ]
        },
    )
    email: str = Field(min_length=3, max_length=254)
    password: str = Field(min_length=1, max_length=1024)


class UserRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    email: str
    role: Role
    site_id: int
    is_active: bool
    created_at: datetime


class UserAdminRead(UserRead):
    granted_site_ids: list[int] = Field(description="researchers: sites they may read")


class UserList(BaseModel):
    data: list[UserAdminRead]
    count: int


class UserCreate(BaseModel):
    model_config = ConfigDict(
        **_STRICT,
        json_schema_extra={
            "examples": [
                {
                    "email": "therapist.b@example.org",
                    "password": "a-long-password-1",
                    "role": "therapist",
                    "site_id": 1,
                }
            ]
        },
    )
    email: str = Field(min_length=3, max_length=254, pattern=r"^[^@\s]+@[^@\s]+$")
    password: str = Field(min_length=8, max_length=1024)
    role: Role
    site_id: int = Field(ge=1, le=2**31 - 1)
    granted_site_ids: list[SiteIdItem] = Field(default_factory=list, max_length=1000)


class UserUpdate(BaseModel):
    model_config = _STRICT
    role: Role | None = None
    site_id: int | None = Field(default=None, ge=1, le=2**31 - 1)
    is_active: bool | None = None
    password: str | None = Field(default=None, min_length=8, max_length=1024)
    granted_site_ids: list[SiteIdItem] | None = Field(default=None, max_length=1000)


class LoginResponse(BaseModel):
    access_token: str
    token_type: Literal["bearer"] = "bearer"
    user: UserRead
