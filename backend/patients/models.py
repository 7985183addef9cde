"""Patients: pseudonymous by design (a code unique within the site, never a name)."""

from __future__ import annotations

from datetime import date, datetime
from typing import Any

from sqlalchemy import JSON, CheckConstraint, Date, ForeignKey, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from backend.db import Base, UTCDateTime, utcnow

#: pulse width no station may exceed, whatever a patient's record says
PULSE_WIDTH_CEILING_US = 300


class Patient(Base):
    __tablename__ = "patient"
    __table_args__ = (
        UniqueConstraint("site_id", "code", name="site_code"),
        CheckConstraint("affected_side IN ('left', 'right')", name="affected_side"),
        CheckConstraint("upper_arm_length_m > 0 AND upper_arm_length_m < 1", name="upper_arm"),
        CheckConstraint("forearm_length_m > 0 AND forearm_length_m < 1", name="forearm"),
        CheckConstraint("hand_length_m > 0 AND hand_length_m < 1", name="hand"),
        CheckConstraint(
            "max_pulse_width_us > 0 AND max_pulse_width_us <= 300", name="max_pulse_width"
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("site.id", ondelete="RESTRICT"), index=True)
    code: Mapped[str] = mapped_column(String(40))
    sex: Mapped[str | None] = mapped_column(String(10), default=None)
    birth_year: Mapped[int | None] = mapped_column(default=None)
    affected_side: Mapped[str] = mapped_column(String(5))
    dominant_side: Mapped[str | None] = mapped_column(String(5), default=None)
    stroke_type: Mapped[str | None] = mapped_column(String(20), default=None)
    stroke_date: Mapped[date | None] = mapped_column(Date, default=None)
    height_m: Mapped[float | None] = mapped_column(default=None)
    mass_kg: Mapped[float | None] = mapped_column(default=None)
    upper_arm_length_m: Mapped[float] = mapped_column(default=0.30)
    forearm_length_m: Mapped[float] = mapped_column(default=0.27)
    hand_length_m: Mapped[float] = mapped_column(default=0.18, server_default="0.18")
    #: True when the segment length was derived (from height or population means)
    upper_arm_estimated: Mapped[bool] = mapped_column(default=False, server_default="0")
    forearm_estimated: Mapped[bool] = mapped_column(default=False, server_default="0")
    hand_estimated: Mapped[bool] = mapped_column(default=True, server_default="1")
    max_pulse_width_us: Mapped[int] = mapped_column(
        default=PULSE_WIDTH_CEILING_US, server_default=str(PULSE_WIDTH_CEILING_US)
    )
    notes: Mapped[str] = mapped_column(Text, default="", server_default="")
    #: a simulated patient's virtual patient (sim.population.draw): preset, seed, overrides;
    #: NULL preset for a real patient (migration 20261215_0010)
    population_preset: Mapped[str | None] = mapped_column(String(30), default=None)
    population_seed: Mapped[int | None] = mapped_column(default=None)
    population_overrides: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    #: the in-silico study a simulated patient belongs to (backend.studies); NULL otherwise
    study_id: Mapped[int | None] = mapped_column(
        ForeignKey("study.id", ondelete="RESTRICT"), default=None, index=True
    )
    archived_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), default=None
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    #: days a pseudonymised export adds to every date (drawn once; backend.reports.research)
    export_date_shift_days: Mapped[int | None] = mapped_column(default=None)
