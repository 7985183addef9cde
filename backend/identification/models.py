"""Fitted muscle models (paper 003's Hammerstein IRC + LAD) and recovery states, per patient."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, ForeignKey, Index, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from backend.db import Base, UTCDateTime, utcnow


class MuscleModel(Base):
    """One identification of one muscle: parameters as ``sim.muscle.HammersteinMuscle.params()``."""

    __tablename__ = "muscle_model"
    __table_args__ = (Index("ix_muscle_model_patient_fitted", "patient_id", "muscle", "fitted_at"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patient.id", ondelete="CASCADE"))
    muscle: Mapped[str] = mapped_column(String(40))
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    vaf: Mapped[float]
    excitation: Mapped[str] = mapped_column(String(40), default="")
    fitted_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("rehab_session.id", ondelete="SET NULL"), default=None
    )


class RecoveryRecord(Base):
    """The virtual patient's ``sim.patient.RecoveryState`` after the latest trial, per kind."""

    __tablename__ = "recovery_state"
    __table_args__ = (UniqueConstraint("patient_id", "kind"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patient.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(40))
    state: Mapped[dict[str, Any]] = mapped_column(JSON)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("rehab_session.id", ondelete="SET NULL"), default=None
    )
