"""A study, its randomised virtual patients and the chain of their sessions.

A study's patients are ordinary ``patient`` rows (simulated: population preset, seed and
overrides on the record) with ``patient.study_id`` set, so every page, report and export
works on them unchanged; ``study_patient`` stores the seeded randomisation to an arm, and
``study_session`` the k-th session of each patient. Its unique (study, patient, number)
is what keeps two writers (the worker chaining the next session, the reaper catching up
on a chain the worker did not finish) from creating the same session twice.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from backend.db import Base, UTCDateTime, utcnow

#: a study's statuses: ``running`` chains sessions, ``paused`` holds the queued ones and
#: starts no new one, ``cancelled`` and ``completed`` are final
STUDY_STATUSES = ("running", "paused", "cancelled", "completed")


class Study(Base):
    __tablename__ = "study"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(120))
    site_id: Mapped[int] = mapped_column(ForeignKey("site.id", ondelete="RESTRICT"), index=True)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), default=None
    )
    population_preset: Mapped[str] = mapped_column(String(30))
    population_overrides: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    seed: Mapped[int]
    n_patients: Mapped[int]
    #: [{"name", "kind", "protocol"}], in the order the results compare them (first = reference)
    arms: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    sessions_per_patient: Mapped[int]
    #: outcome measure names (backend.studies.results.OUTCOMES and the kinds' metrics)
    outcomes: Mapped[list[str]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(20), default="running")
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)


class StudyPatient(Base):
    """The stored randomisation: patient ``number`` (1..n) of the study is in arm ``arm``."""

    __tablename__ = "study_patient"
    __table_args__ = (UniqueConstraint("study_id", "number", name="study_patient_number"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("study.id", ondelete="CASCADE"), index=True)
    patient_id: Mapped[int] = mapped_column(
        ForeignKey("patient.id", ondelete="RESTRICT"), unique=True
    )
    number: Mapped[int]
    arm: Mapped[int]


class StudySession(Base):
    """Session ``number`` (1..sessions_per_patient) of a study patient."""

    __tablename__ = "study_session"
    __table_args__ = (
        UniqueConstraint("study_id", "patient_id", "number", name="study_session_number"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("study.id", ondelete="CASCADE"), index=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patient.id", ondelete="RESTRICT"))
    number: Mapped[int]
    session_id: Mapped[int] = mapped_column(
        ForeignKey("rehab_session.id", ondelete="CASCADE"), unique=True
    )
