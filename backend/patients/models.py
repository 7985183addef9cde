"""Patients: pseudonymous by design (a code, never a name)."""

from __future__ import annotations

from datetime import date, datetime

from sqlalchemy import CheckConstraint, Date, ForeignKey, String
from sqlalchemy.orm import Mapped, mapped_column

from backend.db import Base, UTCDateTime, utcnow


class Patient(Base):
    __tablename__ = "patient"
    __table_args__ = (
        CheckConstraint("affected_side IN ('left', 'right')", name="affected_side"),
        CheckConstraint("upper_arm_length_m > 0 AND upper_arm_length_m < 1", name="upper_arm"),
        CheckConstraint("forearm_length_m > 0 AND forearm_length_m < 1", name="forearm"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(40), unique=True)
    affected_side: Mapped[str] = mapped_column(String(5))
    birth_year: Mapped[int | None] = mapped_column(default=None)
    stroke_date: Mapped[date | None] = mapped_column(Date, default=None)
    upper_arm_length_m: Mapped[float] = mapped_column(default=0.30)
    forearm_length_m: Mapped[float] = mapped_column(default=0.27)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), default=None
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
