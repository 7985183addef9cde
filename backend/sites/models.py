"""Sites (clinics): every user and every patient belongs to one."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, String
from sqlalchemy.orm import Mapped, mapped_column

from backend.db import Base, UTCDateTime, utcnow
from backend.sites.time_zones import DEFAULT_TIME_ZONE, default_time_zone

DEFAULT_SITE_CODE = "default"


class Site(Base):
    __tablename__ = "site"

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(40), unique=True)
    name: Mapped[str] = mapped_column(String(200))
    # IANA zone: session days and report dates are in it; stored times stay UTC
    time_zone: Mapped[str] = mapped_column(
        String(64), default=default_time_zone, server_default=DEFAULT_TIME_ZONE
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class SiteGrant(Base):
    """A researcher's read access to a site other than their own."""

    __tablename__ = "site_grant"

    user_id: Mapped[int] = mapped_column(
        ForeignKey("user_account.id", ondelete="CASCADE"), primary_key=True
    )
    site_id: Mapped[int] = mapped_column(
        ForeignKey("site.id", ondelete="CASCADE"), primary_key=True
    )
