"""Clinical assessments at item level; a correction adds a version, never overwrites one."""

from __future__ import annotations

from datetime import date, datetime
from typing import Any

from sqlalchemy import JSON, CheckConstraint, Date, ForeignKey, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from backend.db import Base, UTCDateTime, utcnow


class Assessment(Base):
    __tablename__ = "assessment"
    __table_args__ = (CheckConstraint("instrument IN ('fmaue', 'arat')", name="instrument"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(
        ForeignKey("patient.id", ondelete="RESTRICT"), index=True
    )
    instrument: Mapped[str] = mapped_column(String(10))
    current_version: Mapped[int] = mapped_column(default=1)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), default=None
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class AssessmentVersion(Base):
    __tablename__ = "assessment_version"
    __table_args__ = (
        UniqueConstraint("assessment_id", "version", name="assessment_version_number"),
        CheckConstraint("phase IN ('baseline', 'interim', 'discharge', 'follow_up')", name="phase"),
        CheckConstraint("arm IN ('left', 'right')", name="arm"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    assessment_id: Mapped[int] = mapped_column(
        ForeignKey("assessment.id", ondelete="CASCADE"), index=True
    )
    version: Mapped[int]
    assessed_on: Mapped[date] = mapped_column(Date)
    assessor: Mapped[str] = mapped_column(String(120))
    phase: Mapped[str] = mapped_column(String(20))
    arm: Mapped[str] = mapped_column(String(5))
    items: Mapped[dict[str, int]] = mapped_column(JSON)
    implied_items: Mapped[list[str]] = mapped_column(JSON, default=list)
    subtotals: Mapped[dict[str, int]] = mapped_column(JSON)
    total: Mapped[int]
    notes: Mapped[str] = mapped_column(Text, default="")
    reason: Mapped[str] = mapped_column(Text, default="")
    changed_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), default=None
    )
    changed_by_email: Mapped[str | None] = mapped_column(String(254), default=None)
    changed_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    def values(self) -> dict[str, Any]:
        return {
            "assessed_on": self.assessed_on.isoformat(),
            "assessor": self.assessor,
            "phase": self.phase,
            "arm": self.arm,
            "items": self.items,
            "total": self.total,
            "subtotals": self.subtotals,
            "notes": self.notes,
        }
